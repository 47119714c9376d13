# Tiny end-to-end run for a CPU: 6 + 3 robots, 2 generations, RevDE 4 x 3, 2-second episodes on CPU
# MuJoCo at implicitfast 5 ms. Runs on 2 cores in well under 2 minutes:
#   mjxevo run configs/smoke.yaml --seed 0 --out runs/smoke
name: smoke
profile: reference
task: rotation
brain_reproduction: sexual
inheritance: lamarckian
physics: implicit5ms_floor
engine: cpu
duration: 2.0
evolution:
  population_size: 6
  offspring_size: 3
  generations: 2
learning:
  population_size: 4
  generations: 3
