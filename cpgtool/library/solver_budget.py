"""How much work one IPOPT solve of a library build may take: an iteration limit and a
wall-clock limit, from the recipe's ``[library]`` table (``max_solver_iterations``,
``max_solver_seconds``) or the builder's defaults; a solve that runs out of either is a
located error naming the recipe key, never a build that runs on without end."""

from __future__ import annotations

from dataclasses import dataclass

from cpgtool.core.errors import CpgtoolError

#: Documented ranges of the two recipe keys.
ITERATION_RANGE = (1, 100_000)
SECONDS_RANGE = (1.0, 86_400.0)
_OUT_OF_BUDGET = {
    "Maximum_Iterations_Exceeded": ("iterations", "max_solver_iterations"),
    "Maximum_WallTime_Exceeded": ("seconds", "max_solver_seconds"),
    "Maximum_CpuTime_Exceeded": ("seconds", "max_solver_seconds"),
}


@dataclass(frozen=True)
class SolverBudget:
    iterations: int
    seconds: float

    @classmethod
    def from_fields(cls, lib, iterations: int, seconds: float) -> SolverBudget:
        """The ``[library]`` table's limits, else the given defaults."""
        return cls(
            lib.integer(
                "max_solver_iterations",
                iterations,
                minimum=ITERATION_RANGE[0],
                maximum=ITERATION_RANGE[1],
            ),
            lib.number(
                "max_solver_seconds", seconds, minimum=SECONDS_RANGE[0], maximum=SECONDS_RANGE[1]
            ),
        )

    def ipopt_options(self) -> dict:
        return {"ipopt.max_iter": self.iterations, "ipopt.max_wall_time": self.seconds}

    def check(self, status: str, what: str, file: str | None = None) -> None:
        """Raise where IPOPT stopped because this budget ran out."""
        if status in _OUT_OF_BUDGET:
            unit, key = _OUT_OF_BUDGET[status]
            limit = self.iterations if unit == "iterations" else f"{self.seconds:g}"
            raise CpgtoolError(
                f"{what}: IPOPT ran out of its budget of {limit} {unit} (raise library.{key})",
                file=file,
                field=f"library.{key}",
            )
