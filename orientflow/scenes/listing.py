"""``orientflow-scenes``: list the packaged (SYNTHETIC) scenes, check or convert scene files.

    orientflow-scenes                      # every packaged scene with its provenance
    orientflow-scenes list rice_10mm       # one scene, with its full provenance
    orientflow-scenes check my_scene.h5    # validate a file (.h5, .mat, .npz)
    orientflow-scenes convert data.mat scene.h5 --convention long_axis --r-g 0.634 \\
        --map u=U --map v=V --window-matlab 5 110 25 55

User errors (an :class:`~orientflow.errors.OrientflowError`, e.g. a malformed file, and a
destination that cannot be written) print one line on stderr and exit with status 2; nothing
is written for a refused scene.  Anything else is a bug and shows its traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from orientflow.errors import OrientflowError
from orientflow.lifetime import command
from orientflow.scenes.importers import read_mapping
from orientflow.scenes.io import (
    ALL_PACKAGED_SCENES,
    describe,
    load_scene,
    load_scene_isolated,
    read_scene,
    save_scene,
)
from orientflow.scenes.scene import Scene, SceneError


def _summary(scene: Scene) -> str:
    ny, nx = scene.shape
    measurement = "none" if scene.measurement is None else scene.measurement_convention
    lines = [f"{scene.name}: {nx} x {ny} nodes (x by y), dx = {scene.dx:g} mm, "
             f"dy = {scene.dy:g} mm, r_g = {scene.r_g:+.4f}",
             f"  measurement: {measurement}, window: {scene.window or 'whole grid'}, "
             f"exact gradient: {'yes' if scene.grad_exact is not None else 'no'}"]
    eigenvalues = np.linalg.eigvalsh(scene.A_inlet)
    lines.append(f"  inlet: {scene.shape[1]} realisable tensors (trace 1, eigenvalues in "
                 f"[{eigenvalues.min():.4g}, {eigenvalues.max():.4g}])")
    if scene.provenance.get("synthetic"):
        lines.append("  SYNTHETIC scene: no conclusion about real grains can be drawn from it")
    lift = scene.provenance.get("inlet_lift")
    if lift:
        lines.append(f"  inlet lifted from the measurement: {lift}")
    return "\n".join(lines)


# What ``convert`` writes: an HDF5 scene file (docs/scene-format.md), under its suffix.
CONVERT_SUFFIXES = (".h5", ".hdf5")


def _check_destination(source: str, destination: str) -> None:
    """Refuse a destination that is not named as a scene file, or that is the source itself
    (the same path, or the same file through a symlink or a hard link)."""
    if destination.endswith(("/", os.sep)):  # Path() would drop the slash: out.h5/ -> out.h5
        raise SceneError(f"convert writes a file: the destination {destination!r} names a "
                         "directory")
    if Path(destination).suffix.lower() not in CONVERT_SUFFIXES:
        raise SceneError(f"convert writes HDF5 scene files: the destination {destination!r} "
                         f"must end in {' or '.join(CONVERT_SUFFIXES)}")
    same = Path(source).resolve() == Path(destination).resolve()
    try:
        same = same or os.path.samefile(source, destination)
    except OSError:  # the destination does not exist yet (or the source does not)
        pass
    if same:
        raise SceneError(f"convert would overwrite its source {source!r} with "
                         f"{destination!r}; choose another destination")


def _write_checked(scene: Scene, destination: Path) -> Path:
    """Write ``scene`` to ``destination`` only if the file reads back as a scene: written
    beside it under a temporary name, read with the scene reader, then renamed."""
    temporary = destination.with_name(f".{destination.name}.{os.getpid()}.convert.h5")
    try:
        save_scene(scene, temporary)
        read_scene(temporary)
        os.replace(temporary, destination)
    except OSError as error:
        raise SceneError(f"cannot write {str(destination)!r} "
                         f"({error.strerror or error})") from None
    except SceneError as error:
        raise SceneError(f"the converted scene would not load, so {str(destination)!r} "
                         f"was not written: {error}") from None
    finally:
        try:
            temporary.unlink(missing_ok=True)
        except OSError:
            pass
    return destination


def _import_options(args: argparse.Namespace) -> dict[str, Any]:
    options: dict[str, Any] = {}
    mapping: dict[str, str] = {}
    if args.mapping:
        mapping.update(read_mapping(args.mapping))
    for item in args.map or []:
        key, sep, value = item.partition("=")
        if not sep or not key or not value:
            raise SceneError(f"--map {item!r} must look like NAME=VARIABLE, e.g. --map Q11=qxx")
        mapping[key] = value
    if mapping:
        options["mapping"] = mapping
    for key in ("convention", "name", "lift_method", "lift_fraction", "out_of_plane",
                "missing", "layout", "y_axis", "r_g", "geometry"):
        if getattr(args, key, None) is not None:
            options[key] = getattr(args, key)
    if args.window_matlab:
        options["window_matlab"] = tuple(args.window_matlab)
    if args.window:
        options["window"] = tuple(args.window)
    return options


def _add_import_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("import options (.mat and .npz only)")
    group.add_argument("--map", action="append", metavar="NAME=VARIABLE",
                       help="file variable holding an orientflow variable (repeatable)")
    group.add_argument("--mapping", metavar="YAML", help="YAML file of NAME: VARIABLE lines")
    group.add_argument("--convention", choices=("symmetry_axis", "long_axis", "spectral"))
    group.add_argument("--r-g", dest="r_g", type=float, help="grain shape ratio in (-1, 1)")
    group.add_argument("--name")
    group.add_argument("--window-matlab", type=int, nargs=4,
                       metavar=("ROW_FIRST", "ROW_LAST", "COL_FIRST", "COL_LAST"),
                       help="analysis window, 1-based inclusive")
    group.add_argument("--window", type=int, nargs=4,
                       metavar=("ROW_START", "ROW_STOP", "COL_START", "COL_STOP"),
                       help="analysis window, 0-based half-open")
    group.add_argument("--lift-method", choices=("round_trip", "fixed_share", "thesis"),
                       help="inlet lift (default round_trip; docs/lifts.md)")
    group.add_argument("--lift-fraction", type=float,
                       help="round_trip: out-of-plane fraction f in [0, 1] (default 1/3)")
    group.add_argument("--out-of-plane", type=float)
    group.add_argument("--missing", choices=("refuse", "mask"))
    group.add_argument("--layout", choices=("yx", "xy"))
    group.add_argument("--y-axis", dest="y_axis", choices=("down", "up"))
    group.add_argument("--geometry", choices=("planar", "axisymmetric"),
                       help="axisymmetric: x is the radius of a swirl-free silo or hopper")


@command("orientflow-scenes")
def main(argv: list[str] | None = None) -> int:
    """Entry point of ``orientflow-scenes``; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="orientflow-scenes",
        description="List the packaged SYNTHETIC scenes, or check/convert a scene file.")
    commands = parser.add_subparsers(dest="command")
    listing = commands.add_parser("list", help="packaged scenes and their provenance")
    listing.add_argument("names", nargs="*", metavar="NAME",
                         help=f"one of {', '.join(ALL_PACKAGED_SCENES)} (default: all)")
    check = commands.add_parser("check", help="load and validate a scene file")
    check.add_argument("path")
    _add_import_arguments(check)
    convert = commands.add_parser("convert", help="import a .mat/.npz file, write a scene .h5")
    convert.add_argument("source")
    convert.add_argument("destination")
    _add_import_arguments(convert)
    args = parser.parse_args(argv)

    try:
        if args.command in (None, "list"):
            names = getattr(args, "names", None) or list(ALL_PACKAGED_SCENES)
            unknown = [name for name in names if name not in ALL_PACKAGED_SCENES]
            if unknown:
                raise SceneError(f"unknown packaged scene(s) {', '.join(unknown)}; choose from "
                                 f"{', '.join(ALL_PACKAGED_SCENES)}")
            print("Packaged scenes are SYNTHETIC: each measurement is generated by a declared "
                  "truth model, not measured; no conclusion about real rice, lentils or beads "
                  "can be drawn from them.\n")
            for name in names:
                print(describe(name))
                if len(names) == 1:
                    provenance = load_scene(name).provenance
                    print("  provenance: " + json.dumps(provenance, indent=2)
                          .replace("\n", "\n  "))
                print()
        elif args.command == "check":
            print(_summary(load_scene_isolated(args.path, **_import_options(args))))
            print("  ok")
        elif args.command == "convert":
            _check_destination(args.source, args.destination)
            scene = load_scene_isolated(args.source, **_import_options(args))
            path = _write_checked(scene, Path(args.destination))
            print(_summary(scene))
            print(f"  wrote {path}")
    except OrientflowError as error:
        print(f"orientflow-scenes: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
