# Figure 1, QuadX-Waypoints, full size: the paper's setting from configs/quadx_waypoints.yaml (1.5M
# steps, lr 1e-4, epsilon 0.15, T = 5000), 1 and 2 options x 16 seeds. Host-stepped (PyBullet), so
# cells run one after another: ~2.4 h per cell on a 2-core CPU (176 env steps/s while training).
# Needs the pyflyt extra (see README).
config: quadx_waypoints
options: [1, 2]
seeds: 16
