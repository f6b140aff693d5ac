# An analytic axisymmetric silo built on the fly (no measurement: solved, not scored).
# Any keyword of orientflow.kinematic_silo can be overridden, e.g. scene.generator.B=3.
generator:
  _target_: orientflow.kinematic_silo
  orifice_radius: 5.0
  B: 2.0
  nx: 39
  ny: 119
label: synthetic_silo
