# One point-navigation episode under the paper's reading (SPEC §0 `clean`): 40 s, tanh outputs, ...
profile: clean
task: navigation
physics:
  integrator: RK4
  timestep: 0.0005
