"""The status codes of a fit's evaluations, as its history stores them per scene
(``"status"`` holds the first non-zero one of an evaluation)."""

OK, SOLVER_FAILED, NON_FINITE, NON_REALISABLE, CONSTRAINT_VIOLATED, LAW_REJECTED = range(6)
STATUS_NAMES = {OK: "ok", SOLVER_FAILED: "solver failed", NON_FINITE: "non-finite score",
                NON_REALISABLE: "non-realisable A", CONSTRAINT_VIOLATED: "eq. 3.20 violated",
                LAW_REJECTED: "law rejected the parameters"}
