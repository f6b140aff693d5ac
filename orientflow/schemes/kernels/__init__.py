"""Optional compiled (numba) row kernels of the march, with the numpy schemes as fallback.

A scheme that has compiled code names its module here (``Scheme.kernel``, e.g.
``"semi_lagrangian"`` for :mod:`orientflow.schemes.kernels.semi_lagrangian`); that module
declares ``STAGES`` (its stage kernels) and ``FUSED`` (its code in the whole-march loop of
:mod:`orientflow.schemes.kernels.march`), and :func:`load` hands them to the driver
(:mod:`orientflow.schemes.march`) as a :class:`CompiledStep`.  The driver then marches with
it and otherwise with the scheme's numpy ``step``, which stays the reference the kernels are
tested against (agreement to 1e-12).  A shipped law that depends on A is evaluated inside
the kernels from its compiled form (:mod:`orientflow.schemes.kernels.laws`); any other law
(a plugin) stays numpy: the driver evaluates it and hands its ``(lam, psi)`` per node to the
kernel, so plugin laws work unchanged.

Kernels are compiled with ``numba.njit(cache=True)`` on first use and cached on disk, so
only the first run on a machine pays the compile time; a later process still pays about
1 s of CPU to import numba, set numba itself up (its first cache load imports scipy.linalg,
among others) and load them.  The cache lives in a folder named after a hash
of the kernel sources (:func:`cache_directory`): numba checks only the timestamp of the file
that defines a kernel, so a kernel calling a changed helper in another kernel module would
otherwise load stale machine code.  Which path a march takes
(:func:`wanted`): ``ORIENTFLOW_NUMBA=auto`` (default) compiles marches big enough to repay
that (``AUTO_MIN_WORK``; a fit asks for the kernels, a single thesis-grid solve does not) and,
once a process has loaded numba, every march; ``always`` or ``never``;
``solve(..., compiled=True/False)`` decides per call.
``ORIENTFLOW_DISABLE_NUMBA=1`` (any value but ``""`` and ``"0"``) forces the numpy path, as
does numba being absent.

Kernels work on a *batch*: ``P`` problems of the same grid shape stacked along a leading
axis (each with its own velocity field, spacing, threshold and ``(lam, psi)``), so a fit
evaluation marches all of its scenes, and a CMA generation all of its candidates, in one
march.  Every node's arithmetic is the same whatever the batch, so a batched solve is
bit-identical to the separate solves.

Planar state ``s = (A11, A12, A22, A33)``; per-node velocity gradient components
``L11, L12, L21, L22`` (1/s) with ``L[a, b] = d v_a / d x_b``.
"""

from __future__ import annotations

import hashlib
import importlib
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from orientflow.errors import ConfigError

DISABLE_VARIABLE = "ORIENTFLOW_DISABLE_NUMBA"
CACHE_VARIABLE = "NUMBA_CACHE_DIR"
MODE_VARIABLE = "ORIENTFLOW_NUMBA"
MODES = ("auto", "always", "never")
# In "auto" mode a march uses the kernels when it has at least this many node-steps (nodes
# per row x steps x problems): importing numba, its own set-up and loading the cached kernels
# cost 1.1-1.25 s of CPU once per process, which the default scheme's compiled march repaid
# after 38 000 node-steps with linear-zeta and 109 000 with Nadler's law (4 and 12 thesis-grid
# solves) at a load of 30 on 2 cores, 30 000 and 70 000 at a load of 15-20
# (`benchmarks/core_speed.py --load 3`, docs/speed.md): a single solve stays on numpy.
AUTO_MIN_WORK = 70_000
# The failure policy's dependence threshold (:mod:`orientflow.schemes.policy`): a flowing
# node is dependent (invalid) when more than this share of its value comes from untrusted
# nodes (failed or stagnant) along the characteristics.  Measured on an analytic hopper with
# inflow side edges (docs/model.md section 3.2), max error per column on the nodes valid on
# every grid: 0.5 (the nearest-node rule rounds the share to 0 or 1 at every step) and 0.25
# leave nodes fed by the dead zones valid whose max error does not converge; at 0.1
# Crank-Nicolson's first refinement falls to order 0.87; 0.05 and below converge on every
# column with both schemes.  It lives here, in a kernel source, because the compiled
# kernels' cache key (:func:`cache_directory`) hashes only these files and ``land``
# compiles it in as a constant.
DEPENDENCE_SHARE = 0.05

_numba = None
_checked = False
_override: str | None = None
_plain = False  # set when the kernels were defined as plain Python (numba absent or off)


def _kernel_sources() -> list[Path]:
    return sorted(Path(__file__).parent.glob("*.py"))


def cache_directory() -> str:
    """Where the compiled kernels are cached: ``<base>/orientflow-<hash of the kernel
    sources>``, with ``<base>`` the user's ``NUMBA_CACHE_DIR`` or ``~/.cache/numba``
    (``$XDG_CACHE_HOME/numba``).  Any edit of any kernel module starts a new folder."""
    digest = hashlib.sha256(b"".join(path.read_bytes() for path in _kernel_sources())).hexdigest()
    base = os.environ.get(CACHE_VARIABLE) or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "numba")
    return os.path.join(base, f"orientflow-{digest[:16]}")


def _load_numba():
    global _numba, _checked
    if not _checked:
        _checked = True
        try:
            import numba
        except ImportError:
            numba = None
        else:
            # Read by numba when a cached kernel is first defined (below, in jit); set once,
            # before any orientflow kernel exists.
            numba.config.CACHE_DIR = cache_directory()
        _numba = numba
    return _numba


def mode() -> str:
    """``"auto"`` (default), ``"always"`` or ``"never"``: ``ORIENTFLOW_NUMBA``, with
    ``ORIENTFLOW_DISABLE_NUMBA`` (any value but ``""`` and ``"0"``) meaning never, and
    :func:`forced` above both."""
    if _override is not None:
        return _override
    if os.environ.get(DISABLE_VARIABLE, "") not in ("", "0"):
        return "never"
    value = os.environ.get(MODE_VARIABLE, "auto").strip().lower() or "auto"
    aliases = {"1": "always", "true": "always", "on": "always", "0": "never",
               "false": "never", "off": "never"}
    value = aliases.get(value, value)
    if value not in MODES:
        raise ConfigError(f"{MODE_VARIABLE} must be one of {MODES} (or 1/0), got {value!r}")
    return value


def enabled() -> bool:
    """True when compiled kernels can be used: numba importable and the mode not never
    (imports numba)."""
    return mode() != "never" and not _plain and _load_numba() is not None


def loaded() -> bool:
    """Whether this process has already imported numba for the kernels (so that marching
    compiled costs no import; imports nothing)."""
    return _checked and _numba is not None and not _plain and mode() != "never"


def wanted(work: int, requested: bool | None = None) -> bool:
    """Whether a march of ``work`` node-steps uses the kernels: ``requested`` True or False
    decides (unless the mode is never), None leaves it to the mode (``auto``: from
    ``AUTO_MIN_WORK`` node-steps on, or whatever its size once this process has loaded
    numba).  Imports numba only when the answer may be yes."""
    chosen = mode()
    if chosen == "never" or requested is False:
        return False
    # Once numba is loaded (a compiled march ran: only then does a process import it) its
    # fixed costs (import and set-up, about 0.9 s of CPU) are paid, and a compiled single
    # solve costs 0.05-0.8x a numpy one on the thesis grid and on a 20 x 25 grid; a law
    # without a compiled form pays its stage kernels' first load once, 17-44 ms
    # (`benchmarks/kernel_load.py`, docs/speed.md): every later march of the process pays.
    if requested or chosen == "always" or work >= AUTO_MIN_WORK or loaded():
        return enabled()
    return False


@contextmanager
def forced(use_kernels: bool) -> Iterator[None]:
    """Within the block, use the compiled kernels for every march (if numba is there) or the
    numpy path only; for benchmarks and tests that compare the two in one process."""
    global _override
    previous, _override = _override, "always" if use_kernels else "never"
    try:
        yield
    finally:
        _override = previous


def jit(function: Callable) -> Callable:
    """``numba.njit(cache=True)`` of ``function`` when numba is there, else ``function``.

    Compilation happens lazily, at the first call, so importing orientflow costs nothing; the
    plain-Python function is kept as ``.py_func`` either way.
    """
    return _define(function, inline=False)


def inlined(function: Callable) -> Callable:
    """:func:`jit`, and inlined into every jitted caller (numba's ``inline="always"``): for
    the per-node helpers of the kernels' loops, which numba otherwise leaves as calls that
    pay, per node, the call and a reference-count increment and decrement for every array
    argument (docs/speed.md, "Compiled laws")."""
    return _define(function, inline=True)


def _define(function: Callable, inline: bool) -> Callable:
    global _plain
    numba = None if mode() == "never" else _load_numba()
    if numba is None:  # kernels defined without numba stay unused in this process
        _plain = True
        function.py_func = function  # type: ignore[attr-defined]
        return function
    return numba.njit(cache=True, nogil=True, error_model="numpy",
                      inline="always" if inline else "never")(function)


@dataclass(frozen=True)
class CompiledStep:
    """A scheme's compiled step on the planar space.

    Attributes:
        stages: the stage kernels, each with the signature of
            :func:`orientflow.schemes.kernels.explicit.explicit_step` (the last stage returns
            the count of diverged problems, the others 0); the driver evaluates a law that
            depends on A before each stage at that stage's input states.
        fused: the scheme's code in :func:`orientflow.schemes.kernels.march.march_rows` (the
            whole march in one call, for laws that need no Python: constant or compiled), or None.
    """

    stages: tuple[Callable, ...]
    fused: int | None


def load(name: str) -> CompiledStep:
    """The compiled step of the kernel module ``name`` (its ``STAGES`` and ``FUSED``)."""
    # Imported by name, on demand: a kernel module imports numba (about 0.5 s of CPU), which
    # a process that never marches compiled should not pay.
    module = importlib.import_module(f"{__name__}.{name}")
    return CompiledStep(tuple(module.STAGES), getattr(module, "FUSED", None))
