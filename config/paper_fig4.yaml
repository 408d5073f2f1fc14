# Plaksiy (2013), figure 4 (and figure 8, its drift): model (3), regular precession.
# Frequencies in rad/s. Load with --params-file (nodes) or --config (qref CLI).
/**:
  ros__parameters:
    model: precession
    k1: -0.015
    k2: 0.025
    k3: -0.025
    xi: 0.6
    eta: 0.8
