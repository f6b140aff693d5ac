# @package _global_
# A fast smoke run on a coarse analytic hopper (a few tenths of a second), scalars only.
defaults:
  - override /scene: synthetic_hopper
  - override /output: minimal

scene:
  generator:
    nx: 40
    ny: 60
    spacing: 3.4
