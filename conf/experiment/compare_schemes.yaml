# @package _global_
# Every marching scheme on one scene with the linear-zeta law (which depends on A, so the
# implicit schemes need Newton): compare Err, E_A, solve time and diagnostics with
# orientflow-compare.  Run with: orientflow -m +experiment=compare_schemes
defaults:
  - override /law: linear_zeta
  - override /output: minimal

hydra:
  sweeper:
    params:
      scheme: implicit,crank_nicolson,implicit_linear,crank_nicolson_linear,heun,explicit
