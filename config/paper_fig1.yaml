# Plaksiy (2013), figure 1 (and figure 5, its drift): model (3), body rates, xi = 0, eta = 1.
# Frequencies in rad/s. Load with --params-file (nodes) or --config (qref CLI).
/**:
  ros__parameters:
    model: precession
    k1: -0.015
    k2: 0.025
    k3: 0.045
    xi: 0.0
    eta: 1.0
