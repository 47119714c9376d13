# One rotation episode as the published runs simulated it (SPEC §0 `reference`, §1.6 physics).
profile: reference
task: rotation
physics:
  integrator: RK4
  timestep: 0.0005
  solver: Newton
  iterations: 100
  ls_iterations: 50
  tolerance: 1.0e-8
  cone: pyramidal
  self_collision: true
