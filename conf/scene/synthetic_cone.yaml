# An analytic axisymmetric conical hopper (radial flow into the apex) built on the fly (no
# measurement: solved, not scored).  Any keyword of orientflow.conical_hopper can be
# overridden, e.g. scene.generator.half_angle_deg=20.
generator:
  _target_: orientflow.conical_hopper
  half_angle_deg: 30.0
  outlet_radius: 5.0
  nx: 39
  ny: 119
label: synthetic_cone
