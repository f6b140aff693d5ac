# The orientflow experiment: which scenes, law, scheme and optimizer, and what to write.
# `orientflow --cfg job` prints it resolved; `orientflow --help` lists the groups.
defaults:
  # Typed schema of solve/fit/output (orientflow/experiment/config.py): keys and types checked on composing.
  - orientflow_schema
  - scene: rice_10mm
  - law: nadler
  - scheme: semi_lagrangian
  - gradient: auto
  # The closure of A4:D in eq. 2.12 (sets solve.closure): quadratic, hybrid, ibof, orf.
  - closure: quadratic
  - optimizer: none
  - output: standard
  - _self_
  # A preset of conf/experiment/ (experiment=thesis), merged after this file: its values win.
  - experiment: null
  - override hydra/job_logging: orientflow

# "solve_and_score": fit (only when optimizer has a _target_), then solve and score every
# scene.  Another workflow is a module of orientflow.experiment.workflows, picked by its name.
workflow: solve_and_score

# orientflow.SolveOptions, shared by every scheme (orientflow/schemes/options.py).
solve:
  substeps: 1
  v_min: 1.0e-3
  # "mask" keeps going past a failed node (held, marked invalid, excluded from scores and
  # counted in the diagnostics); "raise" fails the run at the first failed step.
  on_failure: mask
  exact_gradient: false
  # Nodes whose downward velocity is below this many times the estimated noise level of
  # u, v are stagnant (held, marked invalid, not scored); 0 disables the rule.
  stagnant_noise: 1.0
  # The noise level of u, v in mm/s if you know it (null: estimated from the field).
  velocity_noise: null
  space: auto
  divergence_bound: 10.0
  # A Courant number |u/v| dy/(substeps dx) above this is a failure (null: no limit).
  max_courant: null
  check: true             # the realisability check of each result (a few ms)
  # Compiled kernels (true/false); null: a fit uses them, a single solve as ORIENTFLOW_NUMBA says.
  compiled: null
  # (solve.gradient is set by the gradient group: gradient=NAME; solve.closure by the
  # closure group: closure=NAME; solve.kinematics is what a fit hands its solves, never set
  # here.)

# Scores: E_A compares the 2D trace-1 forms "T" (default; bounded, every node weighs about
# the same) or the traceless forms "Q" (outliers near isotropic nodes); docs/lifts.md.
score:
  representation: T

# The inlet row of a scene lifted from its 2D measurement (round-trip lift, docs/lifts.md):
# its out-of-plane fraction f is not measured.  "fit": estimate f per scene for the run's law
# (and again for a fitted law); "keep": the scene file's own; or a number in [0, 1].
inlet:
  fraction: fit
  objective: e_a          # what the estimate of f minimises: "e_a" or "err"
  rounds: 1               # thesis workflow: fits in a row, f re-estimated before each

# Keyword arguments of orientflow.fitting.driver.fit (used only when an optimizer is chosen).
fit:
  objective: err          # "err" (thesis 3.3) or "e_a" (eq. 4.5)
  reduce: mean            # combine the scenes of a joint fit by "mean" or "sum"
  num_workers: 1          # processes solving a batch's scenes in parallel
  free: null              # parameters to fit (null: all), e.g. [lam_a, lam_b]
  bounds: null            # narrower bounds, e.g. {lam_a: [0, 1]}
  constraints: none       # thesis eq. 3.20: "none", "penalty", "hard" or "feasible"
  constraint_weight: 1.0
  failure_penalty: null
  # "fit": each lifted inlet's out-of-plane fraction f is a parameter of the fit (one per
  # scene, in [0, 1], started from inlet.fraction's choice), fitted jointly with the law;
  # "fixed": the inlets chosen before the fit held, f re-estimated for the fitted law after
  # it; "profile": f re-estimated per scene for every candidate law (~12x the solves)
  inlet_fraction: fit
  progress_interval_s: 10.0   # s between progress lines in the log
  uncertainty: true       # local uncertainty at the optimum (docs/fitting.md)

# Global checks after a fit (docs/fitting.md): profiles and a parametric bootstrap, run as
# independent refits by an executor ("processes", "serial" or "dask").
checks:
  profile: []             # parameters to profile, e.g. [lam_a, psi_c]
  profile_points: 9
  profile_width: 3.0      # grid half-width in standard errors
  bootstrap: 0            # replicates (0: none)
  bootstrap_standard_errors: true   # each refit's local s.e. (for coverage)
  seed: 0
  executor: processes
  num_workers: 1
  address: null           # dask scheduler address; null: a local cluster
  figures: true           # profiles.png, bootstrap_pairs.png of the checks run
  budget: null            # evaluations per refit (null: the optimizer's budget)

hydra:
  job:
    name: orientflow
    chdir: false
  # Relative to the directory orientflow is started in.  Microseconds keep runs started in
  # the same second apart.  A name says what differs: the scene, law and scheme, then the
  # run's other overrides in short form (orientflow.naming), e.g. "..._lam_a=0.5+x_order=2";
  # a sweep directory names what it sweeps and each job gets a numbered subdirectory.
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S.%f}_${orientflow_label:${scene}}_${hydra:runtime.choices.law}_${hydra:runtime.choices.scheme}${orientflow_overrides:${hydra:overrides.task}}
  sweep:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S.%f}_multirun${orientflow_sweep:${hydra:overrides.task}}
    subdir: ${hydra.job.num}_${orientflow_label:${scene}}_${hydra:runtime.choices.law}_${hydra:runtime.choices.scheme}${orientflow_overrides:${hydra:overrides.task}}
  help:
    app_name: orientflow
    header: |-
      orientflow: march the grain-orientation model through a hopper scene, score it against
      the measurement and (with an optimizer) fit the parameter law.  Choose with group=option
      and key=value overrides; -m sweeps comma-separated values.  Results: docs/artifacts.md.
    footer: |-
      Examples:
        orientflow law=linear_zeta scheme=crank_nicolson output=full
        orientflow -m scene=rice_10mm,lentil_10mm law=nadler,linear_zeta
        orientflow -m law=linear_zeta law.lam_a=0.1,0.5,1.0
        orientflow-compare outputs --plot e_a:law.lam_a --html report.html
      Use --cfg job to print the resolved config without running.
  callbacks:
    output_directory_check:
      _target_: orientflow.app.OutputDirectoryCheck
