# One point-navigation episode as published: 60 s, steering on (SPEC §1.7, §7.1).
profile: reference
task: navigation
physics:
  integrator: RK4
  timestep: 0.0005
  solver: Newton
  iterations: 100
  ls_iterations: 50
  tolerance: 1.0e-8
  cone: pyramidal
  self_collision: true
