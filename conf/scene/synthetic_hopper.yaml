# An analytic kinematic-model hopper built on the fly (no measurement: solved, not scored).
# Any keyword of orientflow.kinematic_hopper can be overridden, e.g. scene.generator.B=3.
generator:
  _target_: orientflow.kinematic_hopper
  outlet_width: 10.0
  B: 2.0
  nx: 78
  ny: 119
label: synthetic_hopper
