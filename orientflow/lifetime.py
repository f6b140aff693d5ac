"""How long the processes and calls of a run may live: workers end with their parent, and a
plugin law's call ends within a time limit.

**Workers die with their parent.**  A parent killed with SIGKILL (or SIGTERM, whose default
action ends the process without running any cleanup) cannot stop its workers; they would
wait for work, or finish theirs and write results, for ever.  :func:`watch_parent` starts a
daemon thread in a worker that ends the worker (``os._exit``) as soon as its parent is gone:
the kernel re-parents an orphan, so ``os.getppid()`` changes.  Every pool orientflow starts
calls it in each worker (the fit's pool, the checks' process and local Dask workers, the
workers of a ``hydra/launcher=joblib`` sweep); ``tests/test_orphans.py`` kills each parent.

**A Ctrl-C while workers start is not lost.**  A SIGINT that lands while ``os.fork`` runs
its at-fork hooks (logging releases its locks there, in the parent and in the new child)
raises KeyboardInterrupt inside the hook, where Python reports "Exception ignored" and drops
it: the parent went on with its fit as if no Ctrl-C had come, and a child still starting
printed a traceback.  :func:`start_pool` forks a pool's workers while a handler only notes
the signal, then raises KeyboardInterrupt in the parent; the children ignore SIGINT from
their initialiser on (:func:`init_worker`).

**A command ends quietly.**  :func:`command` wraps the ``main`` of every console command:
Ctrl-C ends it with one line and exit status 130 (the shell's for SIGINT), and output piped
into a reader that stopped (``orientflow-scenes list | head``) ends it without a
``BrokenPipeError`` traceback.

**A plugin law's call has a time limit.**  A law from a plugin may loop or wait for ever; a
call of it that does not return within :func:`law_time_limit_s` seconds raises
:class:`LawTimeLimit` naming the law, which fails the run (a fit does not take it for a
rejected candidate).  The limit is a ``SIGALRM`` timer, so it acts in a process's main
thread: the run's own process and the fit's and the checks' process workers, whose tasks run
in their main thread.  Where a law is called from another thread (a Dask worker's task
threads) it is not enforced.  A law is code running in the process, so it can defeat the
alarm (catch ``BaseException`` around its wait, or set SIGALRM to be ignored): a watchdog
thread then ends the process :data:`WATCHDOG_GRACE_S` after the limit, once the hooks
registered with :func:`on_hard_stop` (the run's failure record) have had their say.
"""

from __future__ import annotations

# The builtin core of the signal module: no file to find or load before the handler below
# is installed (``import signal`` alone, a module of the standard library, took part of the
# window in which Ctrl-C was Python's traceback).
import _signal
import os
import sys

EXIT_INTERRUPTED = 130  # the shell's status for a process ended by SIGINT
COMMANDS = ("orientflow", "orientflow-compare", "orientflow-scenes", "orientflow-law",
            "orientflow-measure")


def _interrupted_while_importing(signum: int, frame: object) -> None:
    name = os.path.basename(sys.argv[0]) if sys.argv else "orientflow"
    print(f"{name}: interrupted by the user (Ctrl-C)", file=sys.stderr)
    raise SystemExit(EXIT_INTERRUPTED)


def quiet_interrupt_while_importing() -> None:
    """In a console command, make Ctrl-C during the package's imports (numpy, scipy, Hydra:
    up to a second or more on a loaded machine) end like Ctrl-C later, in one line and exit
    130, instead of Python's traceback from inside an import.  :func:`command` restores
    Python's handler when ``main`` starts.  Does nothing for a library user's imports."""
    # The package's __init__ set its own copy of this handler already (before this module
    # was found and loaded) for any program named orientflow*: this one, which command()
    # knows, replaces it in a command, Python's own in anything else.
    early = getattr(sys.modules.get("orientflow"), "_interrupted_while_importing", None)
    current = _signal.getsignal(_signal.SIGINT)
    if current is not _signal.default_int_handler and (early is None or current is not early):
        return  # a handler of the program's own
    if sys.argv and os.path.basename(sys.argv[0]) in COMMANDS:
        _signal.signal(_signal.SIGINT, _interrupted_while_importing)
    elif current is early:
        _signal.signal(_signal.SIGINT, _signal.default_int_handler)


def _standard_streams_open() -> None:
    """In a console command started with a standard stream closed (``orientflow >&-``),
    point that descriptor at /dev/null: the next file opened would take its number, and
    what a library writes to stdout or stderr would land in it (a result file, a log)."""
    if not (sys.argv and os.path.basename(sys.argv[0]) in COMMANDS):
        return
    for descriptor in (0, 1, 2):
        try:
            os.fstat(descriptor)
        except OSError:
            opened = os.open(os.devnull, os.O_RDWR)
            if opened != descriptor:
                os.dup2(opened, descriptor)
                os.close(opened)


# orientflow/__init__.py imports this module first, and this runs before the module's other
# imports: those took up to 0.5 s on a loaded machine (concurrent.futures alone 0.3 s),
# during which a Ctrl-C was still Python's traceback.
quiet_interrupt_while_importing()
_standard_streams_open()

import contextlib  # noqa: E402  (after the handler above, on purpose)
import functools  # noqa: E402
import math  # noqa: E402
import signal  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Iterator  # noqa: E402
from typing import TYPE_CHECKING, Any, TypeVar  # noqa: E402

from orientflow.errors import ConfigError, OrientflowError  # noqa: E402

if TYPE_CHECKING:
    from concurrent.futures import ProcessPoolExecutor

# How often a worker checks that the process that started it is still alive, s.
PARENT_POLL_S = 0.2
# A process started by the `orientflow` command records its pid here; a process that finds
# a pid other than its own is a worker of that run (a joblib or submitit sweep job) and
# watches its parent (orientflow.app).
MAIN_PID_VARIABLE = "ORIENTFLOW_MAIN_PID"
# Seconds one call of a plugin law may take (one row of a march: milliseconds); the
# environment variable, inherited by every worker, overrides it.
LAW_TIME_LIMIT_VARIABLE = "ORIENTFLOW_LAW_TIME_LIMIT_S"
DEFAULT_LAW_TIME_LIMIT_S = 60.0
_WATCHED: set[int] = set()  # parents this process already watches


def _exit_when_orphaned(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    os._exit(1)


def watch_parent(parent_pid: int | None = None) -> None:
    """End this process as soon as ``parent_pid`` (default: the current parent) is no longer
    its parent.  Call it once in a worker; a worker whose parent is already gone ends now.
    """
    parent_pid = os.getppid() if parent_pid is None else int(parent_pid)
    if os.getppid() != parent_pid:  # orphaned before it could start watching
        os._exit(1)
    if parent_pid in _WATCHED:  # a reused worker (joblib runs many jobs in one)
        return
    _WATCHED.add(parent_pid)
    threading.Thread(target=_exit_when_orphaned, args=(parent_pid,), daemon=True,
                     name="orientflow-parent-watch").start()


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs.  A zombie (dead, not yet reaped: a parent that reads the
    command's output before it waits, as ``subprocess.run(capture_output=True)`` does, reaps
    only once every process holding that output has ended) counts as dead."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as handle:
            return handle.read().rsplit(b")", 1)[1].split()[0] not in (b"Z", b"X")
    except FileNotFoundError:
        return False
    except (OSError, IndexError):
        pass  # no /proc (macOS): ask the kernel, which cannot tell a zombie
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, owned by another user
        return True
    return True


def _exit_when_gone(pid: int) -> None:
    while _alive(pid):
        time.sleep(PARENT_POLL_S)
    os._exit(1)


def watch_main(main_pid: int) -> None:
    """In a job of a sweep (a process a launcher started for the ``orientflow`` command
    ``main_pid``), end this process as soon as that command is gone.

    A job may start after its command died: a SIGTERM to a joblib sweep whose jobs were
    still starting left both jobs fitting for minutes, because a job that watched "its
    parent" then watched the process that had adopted it.  So the job watches the command
    by pid: as its parent where it is the parent (a joblib or submitit local job), else by
    polling whether the pid still exists; a job whose command is already gone ends now.
    """
    main_pid = int(main_pid)
    if os.getppid() == main_pid:
        watch_parent(main_pid)
        return
    if not _alive(main_pid):
        os._exit(1)
    if main_pid in _WATCHED:
        return
    _WATCHED.add(main_pid)
    threading.Thread(target=_exit_when_gone, args=(main_pid,), daemon=True,
                     name="orientflow-main-watch").start()


def init_worker(parent_pid: int) -> None:
    """Initialiser of a local process pool's workers: ignore Ctrl-C (the parent handles it
    and ends its workers; a worker prints no traceback of its own) and watch the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    watch_parent(parent_pid)


@contextlib.contextmanager
def ctrl_c_held() -> Iterator[None]:
    """Run the body (a fork) with Ctrl-C held back, then raise the KeyboardInterrupt of a
    SIGINT that arrived meanwhile (the module's docstring says why).  Outside the main
    thread, where no signal handler can be set, the body runs as it is.

    Raises:
        KeyboardInterrupt: a SIGINT arrived while the body ran (unless SIGINT was ignored).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    arrived: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: arrived.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if arrived:
        if callable(previous):
            previous(signal.SIGINT, None)  # Python's default handler raises KeyboardInterrupt
        elif previous != signal.SIG_IGN:
            raise KeyboardInterrupt


def start_pool(pool: ProcessPoolExecutor) -> ProcessPoolExecutor:
    """Start the worker processes of ``pool`` now, holding a Ctrl-C back until they are
    forked (:func:`ctrl_c_held`), and return ``pool``.

    Under the fork start method a pool forks all its workers at its first submit, so one
    trivial job starts them; the pool's ``initializer`` should ignore SIGINT
    (:func:`init_worker`).

    Raises:
        KeyboardInterrupt: a SIGINT arrived while the workers were started.
    """
    with ctrl_c_held():
        pool.submit(int)
    return pool


Main = TypeVar("Main", bound=Callable[..., Any])


class _GuardedStdout:
    """stdout that survives a device that cannot take its output (``>/dev/full``): the
    first failed write is kept in ``failed`` and what follows is dropped, so the command
    finishes its work (a run its result, compare its files) and only then ends with one
    sentence and exit status 1.  A broken pipe still raises (:func:`command` ends the
    command quietly then, as a reader that stopped wants)."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream
        self.failed: OSError | None = None

    def write(self, text: str) -> int:
        if self.failed is None:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                raise
            except OSError as error:
                self.failed = error
        return len(text)

    def flush(self) -> None:
        if self.failed is None:
            try:
                self._stream.flush()
            except BrokenPipeError:
                raise
            except OSError as error:
                self.failed = error

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def _silence_stdout() -> None:
    """Point stdout at /dev/null: Python flushes it again at exit, which must not fail (and
    print "Exception ignored") a second time."""
    if sys.__stdout__ is None:
        return
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.__stdout__.fileno())
    except (OSError, ValueError):
        pass


def command(name: str) -> Callable[[Main], Main]:
    """Decorate a console command's ``main``: Ctrl-C prints ``"<name>: interrupted by the
    user (Ctrl-C)"`` and exits 130; a closed stdout (a pipe whose reader stopped) exits 1
    without a traceback.  What ``main`` returns is returned."""
    def decorate(main: Main) -> Main:
        @functools.wraps(main)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            if signal.getsignal(signal.SIGINT) is _interrupted_while_importing:
                signal.signal(signal.SIGINT, signal.default_int_handler)
            try:
                os.getcwd()
            except FileNotFoundError:  # removed under the shell: Hydra's traceback else
                print(f"{name}: the working directory no longer exists (it was removed); "
                      f"change to an existing one", file=sys.stderr)
                raise SystemExit(1) from None
            stdout = sys.stdout
            # A terminal or pipe of a narrower encoding (PYTHONIOENCODING=ascii, LC_ALL=C on
            # an old Python) gets backslash escapes for what it cannot take, as stderr does,
            # instead of a UnicodeEncodeError traceback (a scene name of another alphabet).
            with contextlib.suppress(AttributeError, ValueError, OSError):
                stdout.reconfigure(errors="backslashreplace")  # type: ignore[union-attr]
            # None: started with stdout closed; its descriptor is /dev/null by now.
            guarded = _GuardedStdout(stdout if stdout is not None else open(os.devnull, "w"))
            sys.stdout = guarded
            try:
                result = main(*args, **kwargs)
                guarded.flush()  # a broken pipe shows here, not at interpreter exit
            except KeyboardInterrupt:
                print(f"{name}: interrupted by the user (Ctrl-C)", file=sys.stderr)
                raise SystemExit(EXIT_INTERRUPTED) from None
            except BrokenPipeError:
                _silence_stdout()
                raise SystemExit(1) from None
            finally:
                if sys.stdout is guarded:
                    sys.stdout = stdout
            if guarded.failed is not None:  # stdout is a full device (>/dev/full)
                print(f"{name}: cannot write to its standard output "
                      f"({guarded.failed.strerror or guarded.failed})", file=sys.stderr)
                _silence_stdout()
                raise SystemExit(1)
            return result
        return wrapper  # type: ignore[return-value]
    return decorate


def exit_without_teardown(status: int = 0) -> None:
    """End a console command that finished: what a normal exit does, less the
    interpreter's teardown.

    Python's exit frees every module and object one by one, about 0.09 s of CPU after an
    ``orientflow output=minimal`` run (docs/speed.md), for memory the operating system takes
    back at once.  This runs the ``atexit`` handlers (logging's flush and close among them),
    flushes the standard streams and ends the process with ``status``.  With any thread but
    the main one still alive (a pool's manager thread, a watchdog), whose shutdown hooks
    only the interpreter's own exit runs, it leaves the exit to the interpreter instead.
    """
    if threading.active_count() > 1:
        raise SystemExit(status)
    import atexit  # (standard library) only here: nothing else needs it

    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            if stream is not None:
                stream.flush()
        except (OSError, ValueError):  # a closed or broken stream: what exit would report
            status = status or 120
    os._exit(status)


class LawTimeLimit(OrientflowError, RuntimeError):
    """A plugin law's call did not return within the time limit."""


# The longest limit: setitimer takes at most about 3e8 s (a C long of microseconds on
# 32 bits; larger values overflow), and a law's call of a day is already a hang.
MAX_LAW_TIME_LIMIT_S = 86400.0


def law_time_limit_s() -> float:
    """The time limit of one plugin-law call, s (``ORIENTFLOW_LAW_TIME_LIMIT_S``, default 60).

    Raises:
        ConfigError: the variable is set but not a number of seconds in (0, 86400].
    """
    text = os.environ.get(LAW_TIME_LIMIT_VARIABLE, "").strip()
    if not text:
        return DEFAULT_LAW_TIME_LIMIT_S
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and 0 < value <= MAX_LAW_TIME_LIMIT_S):
        raise ConfigError(f"{LAW_TIME_LIMIT_VARIABLE} must be a number of seconds above 0 and "
                          f"at most {MAX_LAW_TIME_LIMIT_S:g}, got {text[:40]!r}")
    return value


# After a law's limit expired and the alarm did not end its call, how long the watchdog
# waits before it ends the process, s; and how long the hooks may take to record why.
WATCHDOG_GRACE_S = 5.0
HOOK_LIMIT_S = 10.0
EXIT_LAW_HUNG = 1
_HARD_STOP_HOOKS: list[Callable[[str], None]] = []


@contextlib.contextmanager
def on_hard_stop(hook: Callable[[str], None]) -> Iterator[None]:
    """Within: if the watchdog must end this process (a plugin law defeated its time limit),
    ``hook(message)`` runs first, in the watchdog's thread, for at most
    :data:`HOOK_LIMIT_S` (the run writes its failure record there).  A forked worker does
    not inherit the hooks: its parent records the run."""
    _HARD_STOP_HOOKS.append(hook)
    try:
        yield
    finally:
        with contextlib.suppress(ValueError):
            _HARD_STOP_HOOKS.remove(hook)


def _end_process(message: str) -> None:
    """The watchdog's last act: run the hooks (each within its limit), say why on stderr,
    and end the process without unwinding the stuck main thread."""
    hooks = list(_HARD_STOP_HOOKS)
    for hook in hooks:
        worker = threading.Thread(target=hook, args=(message,), daemon=True,
                                  name="orientflow-hard-stop-hook")
        worker.start()
        worker.join(HOOK_LIMIT_S)
    name = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else "orientflow"
    with contextlib.suppress(Exception):  # stderr may be closed or full: end all the same
        print(f"{name}: {'run failed: ' if hooks else ''}{message}", file=sys.stderr,
              flush=True)
    os._exit(EXIT_LAW_HUNG)


class _Watchdog:
    """One daemon thread per process that ends it (:func:`_end_process`) when an armed
    deadline passes before :meth:`disarm`.  A plugin law is called once per march row, so
    arming and disarming wake the thread only when it would otherwise sleep past the new
    deadline (it re-checks at the deadline it slept for)."""

    def __init__(self) -> None:
        self.condition = threading.Condition()
        self.deadline: float | None = None
        self.waiting_until: float | None = None  # what the thread sleeps for (None: ever)
        self.message = ""
        threading.Thread(target=self._watch, daemon=True, name="orientflow-law-watchdog"
                         ).start()

    def arm(self, deadline: float, message: str) -> None:
        with self.condition:
            self.deadline, self.message = deadline, message
            if self.waiting_until is None or deadline < self.waiting_until:
                self.condition.notify()

    def disarm(self) -> None:
        with self.condition:
            self.deadline = None

    def _watch(self) -> None:
        with self.condition:
            while self.deadline is None or time.monotonic() < self.deadline:
                self.waiting_until = self.deadline
                self.condition.wait(None if self.deadline is None
                                    else max(0.0, self.deadline - time.monotonic()))
            message = self.message
        _end_process(message)


_WATCHDOG: tuple[int, _Watchdog] | None = None  # (the pid it watches in, the watchdog)


def _watchdog() -> _Watchdog:
    global _WATCHDOG
    if _WATCHDOG is None or _WATCHDOG[0] != os.getpid():  # a forked child has no thread
        _WATCHDOG = (os.getpid(), _Watchdog())
    return _WATCHDOG[1]


def _forget_in_child() -> None:
    global _WATCHDOG
    _WATCHDOG = None
    _HARD_STOP_HOOKS.clear()


os.register_at_fork(after_in_child=_forget_in_child)


class WorkerLost(OrientflowError, RuntimeError):
    """A worker process of a pool ended abruptly (the watchdog ended it, or the system did)."""


@contextlib.contextmanager
def worker_loss(what: str) -> Iterator[None]:
    """Within: a pool whose worker process ended abruptly (``BrokenProcessPool``) raises
    :class:`WorkerLost`, one sentence naming ``what`` the workers did, instead of the pool's
    traceback.  The worker's own last words (the watchdog's sentence) are on stderr above."""
    try:
        yield
    except Exception as error:
        # Loaded by then (the pool's own module); not at this module's start-up, which must
        # stay short (the Ctrl-C window above).
        from concurrent.futures.process import BrokenProcessPool
        if not isinstance(error, BrokenProcessPool):
            raise
        raise WorkerLost(f"a worker process ended abruptly while {what} (a plugin law that "
                         f"defeats its time limit is ended by its watchdog; else the system "
                         f"ended it, e.g. out of memory)") from None


class _Expired(BaseException):
    """Raised by the alarm inside the law's code; a BaseException so that the law's own
    ``except Exception`` cannot swallow it."""


def _raise_expired(signum: int, frame: object) -> None:
    raise _Expired


@contextlib.contextmanager
def time_limit(seconds: float, what: str) -> Iterator[None]:
    """Raise :class:`LawTimeLimit` (``"<what> did not return within <seconds> s"``) if the
    body runs longer than ``seconds``.  Acts only in the main thread with no other alarm
    set; elsewhere the body runs without a limit.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGALRM)
    if previous not in (signal.SIG_DFL, signal.SIG_IGN, None) or signal.getitimer(
            signal.ITIMER_REAL)[0] > 0:
        yield  # someone else's alarm (or an enclosing limit) is in charge
        return
    signal.signal(signal.SIGALRM, _raise_expired)
    watchdog = _watchdog()
    # The alarm may come at any bytecode from setitimer on (at once, for a tiny limit), also
    # after the body returned and before it is disarmed: all of it lies inside the try.
    try:
        try:
            watchdog.arm(time.monotonic() + seconds + WATCHDOG_GRACE_S,
                         f"{what} did not return within {seconds:g} s and did not stop when "
                         f"its time limit expired (it catches or ignores the alarm); ended "
                         f"{WATCHDOG_GRACE_S:g} s later")
            signal.setitimer(signal.ITIMER_REAL, seconds)
            yield
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            watchdog.disarm()
    except _Expired:
        raise LawTimeLimit(f"{what} did not return within {seconds:g} s (set "
                           f"{LAW_TIME_LIMIT_VARIABLE} to allow longer)") from None
    finally:
        signal.signal(signal.SIGALRM, previous)

