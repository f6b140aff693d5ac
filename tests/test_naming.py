"""Run names by what differs: the short form of Hydra overrides (orientflow.naming)."""

from __future__ import annotations

from omegaconf import OmegaConf

from orientflow import naming


def test_job_names_show_the_overrides_but_what_the_name_already_says():
    assert naming.job_suffix(["law=linear_zeta", "law.lam_a=0.5", "scheme.x_order=2"]) == (
        "_lam_a=0.5+x_order=2")
    assert naming.job_suffix(["scene=rice_10mm", "law=nadler", "scheme=heun"]) == ""
    assert naming.job_suffix([]) == "" and naming.job_suffix(None) == ""
    # Hydra's own keys say how a run was launched, not what was run.
    assert naming.job_suffix(["hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
                              "hydra.run.dir=x", "+experiment=quick"]) == "_experiment=quick"


def test_values_are_safe_in_file_names():
    assert naming.job_suffix(["scene=file", "scene.names=[/data/run42.h5]",
                              "'fit.bounds={lam_a: [0, 1.5]}'", "~fit.free"]) == (
        "_bounds={lam_a:[0,1.5]}+~free")
    long = "x" * 80
    assert naming.job_suffix([f"law.lam_a={long}"]) == f"_lam_a={long[:47]}~"


def test_clashing_short_keys_stay_whole_and_long_lists_are_counted():
    assert naming.job_suffix(["optimizer.tol=0.1", "fit.tol=0.2"]) == (
        "_optimizer.tol=0.1+fit.tol=0.2")
    many = [f"law.p{n:02d}=0.123456" for n in range(12)]
    suffix = naming.job_suffix(many)
    assert len(suffix) <= naming.MAX_SUFFIX + 1 and suffix.endswith("_more")
    kept = suffix[1:].split("+")
    assert int(kept[-1].split("_")[0]) == 12 - (len(kept) - 1)


def test_sweep_names_list_the_swept_values_and_resolve_once():
    assert naming.sweep_suffix(["law=nadler,linear_zeta", "law.lam_a=0.1,0.5",
                                "output=minimal"]) == (
        "_law=nadler,linear_zeta+lam_a=0.1,0.5+output=minimal")
    assert naming.sweep_suffix(["law.lam_a=range(0,1,0.5)"]) == "_lam_a=0.0,0.5"
    # Cached on the argument as written: a job's config, whose hydra.overrides.task holds
    # only its own values, gets the sweep's name from the cache Hydra copies into it.
    sweep = OmegaConf.create({"hydra": {"overrides": {"task": ["law.lam_a=0.1,0.5"]}},
                              "dir": "${orientflow_sweep:${hydra.overrides.task}}"})
    assert sweep.dir == "_lam_a=0.1,0.5"
    job = OmegaConf.create({"hydra": {"overrides": {"task": ["law.lam_a=0.5"]}},
                            "dir": "${orientflow_sweep:${hydra.overrides.task}}"})
    OmegaConf.copy_cache(from_config=sweep, to_config=job)
    assert job.dir == "_lam_a=0.1,0.5"
