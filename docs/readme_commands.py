"""Run every command of the README and docs/running.md in a fresh clone: ``bash tasks.sh readme``.

Commands are the indented shell lines that start with ``bash tasks.sh``, ``.venv/bin/``,
``orientflow-scenes``, ``orientflow-compare`` or ``eval`` (continuation lines joined), first
the README's, then those of docs/running.md that the README does not have. They run in order
in a fresh ``git clone`` of this checkout's HEAD (so the two set-up commands, ``bash tasks.sh
run`` and ``bash tasks.sh test``, start from nothing), as written, but for what
:func:`adapt` changes and prints:

* fits run as written, to the end of the fit and of what follows it (local uncertainty,
  tables, figures): their budgets are the documents' own, so a crash after the last
  evaluation shows here;
* the SLURM command composes its launcher config (``--cfg hydra``) instead of submitting;
* ``run42.mat`` is written first from a packaged scene (the README's "your file");
* ``eval "$(orientflow -sc install=bash)"`` is checked by asking the completion for
  ``law=lin``.

Then the README's Python examples run (fenced ``python`` blocks and indented blocks that
start with an import), last, so that they read the runs the commands made.

``--list`` prints the commands as run, without running; ``--here`` runs them in this
checkout instead of a clone (its ``outputs/``); ``--skip TEXT`` leaves out commands
containing TEXT (e.g. ``--skip 'tasks.sh test'``).  Exit status 1 if any command failed.
"""

from __future__ import annotations

import argparse
import re
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = (ROOT / "README.md", ROOT / "docs" / "running.md")
STARTS = ("bash tasks.sh", ".venv/bin/", "orientflow-scenes", "orientflow-compare", "eval ")


def readme_commands(readme: Path = ROOT / "README.md") -> list[str]:
    """The README's commands in order (indented lines outside fenced code blocks)."""
    commands, fenced = [], False
    lines = readme.read_text().splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.strip().startswith("```"):
            fenced = not fenced
        elif not fenced and line.startswith("    ") and line.strip().startswith(STARTS):
            command = line.strip()
            while command.endswith("\\") and i + 1 < len(lines):
                i += 1
                command = command[:-1].rstrip() + " " + lines[i].strip()
            commands.append(command)
        i += 1
    return commands


def readme_python(readme: Path = ROOT / "README.md") -> list[str]:
    """The README's Python examples: fenced ``python`` blocks and indented blocks that start
    with an import, dedented."""
    import textwrap

    blocks, current, fenced = [], None, False
    for line in readme.read_text().splitlines():
        stripped = line.strip()
        if stripped.startswith("```"):
            if fenced:
                blocks.append(textwrap.dedent("\n".join(current or [])))
                current, fenced = None, False
            elif stripped == "```python":
                current, fenced = [], True
            continue
        if fenced:
            current.append(line)
        elif current is not None:  # an indented import block
            if line.startswith("    "):
                current.append(line)
            else:
                blocks.append(textwrap.dedent("\n".join(current)))
                current = None
        elif line.startswith("    ") and stripped.startswith(("import ", "from ")):
            current = [line]
    return blocks


def adapt(command: str) -> tuple[str, str]:
    """``(shell command to run, what was changed)`` for one README command."""
    notes = []
    if "submitit_slurm" in command:
        words = [w for w in shlex.split(command) if w != "-m"
                 and not re.fullmatch(r"[\w.]+=[^=]*,[^=]*", w)]
        command = shlex.join([w.replace("<partition>", "debug") for w in words]
                             + ["--cfg", "hydra"])
        notes.append("no SLURM here: composes the launcher config (--cfg hydra)")
    if command.startswith("eval "):
        command = (f"PATH=$PWD/.venv/bin:$PATH; {command}; COMP_LINE='orientflow law=lin'; "
                   "COMP_POINT=${#COMP_LINE}; COMP_CWORD=1; hydra_bash_completion; "
                   'echo "${COMPREPLY[@]}" | grep -q law=linear_zeta')
        notes.append("asks the completion for law=lin")
    if command.startswith("orientflow-scenes"):
        command = ".venv/bin/" + command
    return command, "; ".join(notes)


def write_run42(directory: Path) -> None:
    """``run42.mat``: a packaged scene's fields under the README's variable names."""
    code = (
        "import scipy.io, orientflow\n"
        "s = orientflow.load_scene('rice_10mm')\n"
        "Q = s.measurement\n"
        "scipy.io.savemat('run42.mat', {'x': s.x, 'y': s.y, 'U': s.u, 'V': s.v,\n"
        "                  'q_xx': Q[..., 0, 0], 'q_xy': Q[..., 0, 1]})\n")
    subprocess.run([str(directory / ".venv/bin/python"), "-c", code], cwd=directory,
                   check=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--list", action="store_true", help="print the commands, run none")
    parser.add_argument("--here", action="store_true",
                        help="run in this checkout, not in a fresh clone")
    parser.add_argument("--skip", action="append", default=[], metavar="TEXT",
                        help="leave out commands containing TEXT (repeatable)")
    args = parser.parse_args()
    commands = list(dict.fromkeys(c for document in DOCUMENTS
                                  for c in readme_commands(document)))
    planned = [(c, *adapt(c)) for c in commands if not any(text in c for text in args.skip)]
    # The Python examples last: the load_runs one reads the runs the commands made.
    for block in (b for document in DOCUMENTS for b in readme_python(document)):
        first = block.strip().splitlines()[0]
        planned.append((f"python: {first} ...",
                        ".venv/bin/python - <<'PYTHON'\n" + block + "\nPYTHON", ""))
    if args.list:
        for original, command, note in planned:
            print(f"{original}\n    -> {command}" + (f"\n    ({note})" if note else ""))
        return 0
    with tempfile.TemporaryDirectory(prefix="orientflow-readme-") as scratch:
        if args.here:
            where = ROOT
        else:
            where = Path(scratch) / "orientflow"
            subprocess.run(["git", "clone", "--quiet", str(ROOT), str(where)], check=True)
            dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                                   cwd=ROOT, capture_output=True, text=True).stdout
            if dirty:
                print("note: uncommitted changes of this checkout are not in the clone",
                      file=sys.stderr)
        results = []
        for original, command, note in planned:
            if "run42" in command and not (where / "run42.mat").exists():
                write_run42(where)
            start = time.perf_counter()
            done = subprocess.run(["bash", "-c", command], cwd=where, capture_output=True,
                                  text=True, timeout=1200)
            seconds = time.perf_counter() - start
            ok = done.returncode == 0
            results.append((ok, seconds, original, note))
            print(f"{'ok  ' if ok else 'FAIL'} {seconds:6.1f} s  {original}"
                  + (f"  [{note}]" if note else ""), flush=True)
            if not ok:
                print(textwrap_tail(done.stdout + done.stderr), flush=True)
    failed = sum(not ok for ok, *_ in results)
    print(f"{len(results) - failed} passed, {failed} failed")
    return 1 if failed else 0


def textwrap_tail(text: str, lines: int = 15) -> str:
    return "\n".join("      " + line for line in text.strip().splitlines()[-lines:])


if __name__ == "__main__":
    sys.exit(main())
