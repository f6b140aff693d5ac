"""``python -m orientflow``: solve the default analytic hopper scene and print diagnostics.

The Hydra experiment app replaces this entry point (see the framework issue).
"""

from __future__ import annotations

import orientflow


def main() -> None:
    scene = orientflow.kinematic_hopper()
    solution = orientflow.solve(scene, orientflow.Nadler(), "implicit")
    for key, value in solution.diagnostics.scalars().items():
        print(f"{key}: {value}")


if __name__ == "__main__":
    main()
