# Paper condition: navigation, sexual brain reproduction, darwinian inheritance; semantics profile reference.
# 30 generations of 50 + 25 robots, RevDE 10 x 10 (280 episodes per newborn), SPEC §4-§6.
name: navigation-sexual-darwinian-reference
profile: reference
task: navigation
brain_reproduction: sexual
inheritance: darwinian
physics: fast
engine: mjx-warp  # MuJoCo Warp through MJX (mjxevo[warp]); --engine mjx or cpu overrides
evolution:
  population_size: 50
  offspring_size: 25
  generations: 30
learning:
  population_size: 10
  generations: 10
