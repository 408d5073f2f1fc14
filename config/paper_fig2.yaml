# Plaksiy (2013), figure 2 (and figure 6, its drift): model (3), xi = 40/41, eta = -9/41.
# Frequencies in rad/s. Load with --params-file (nodes) or --config (qref CLI).
/**:
  ros__parameters:
    model: precession
    k1: -0.015
    k2: 0.025
    k3: 0.045
    xi: 0.975609756097561
    eta: -0.21951219512195122
