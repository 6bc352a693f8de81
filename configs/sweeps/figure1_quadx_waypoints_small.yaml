# Figure 1, QuadX-Waypoints, --small: a smoke run only (1 seed, 25k of the paper's 1.5M steps;
# ~2.5 min per cell on a 2-core CPU). Needs the pyflyt extra.
config: quadx_waypoints
set:
  total_steps: 25000
options: [1, 2]
seeds: 1
