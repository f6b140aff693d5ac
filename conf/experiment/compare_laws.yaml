# @package _global_
# Thesis Table 4.2 without fitting: Nadler vs the Table 4.1 linear-zeta law on its four
# scenes.  Run with: orientflow -m +experiment=compare_laws
defaults:
  - override /output: minimal

hydra:
  sweeper:
    params:
      scene: rice_10mm,rice_15mm,lentil_10mm,lentil_15mm
      law: nadler,linear_zeta
