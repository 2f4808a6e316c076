"""A Ctrl-C during an IPOPT solve (cpgtool.library.solver_progress): recorded, not raised
inside CasADi, and the solve stops at the end of the iteration under way; the previous
handler is called with it afterwards and restored."""

from __future__ import annotations

import os
import signal
import threading
import time

import casadi as ca
import numpy as np
import pytest

from cpgtool.library.solver_progress import interrupts_at_iterations, with_progress


def _slow_problem(n: int = 400):
    """A chained Rosenbrock problem that takes IPOPT hundreds of iterations (603 from this
    start with the options below), so the signal lands while it runs."""
    x = ca.MX.sym("x", n)
    f = ca.sum1(100 * (x[1:] - x[:-1] ** 2) ** 2 + (1 - x[:-1]) ** 2)
    return {"x": x, "f": f}


def test_a_ctrl_c_inside_the_solve_stops_it_at_the_next_iteration():
    nlp = _slow_problem()
    seen: list[str] = []
    iterations_at_signal: list[int] = []

    def progress(message: str) -> None:
        seen.append(message)

    opts = {
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": 100000,
        "ipopt.tol": 1e-300,
        "ipopt.acceptable_iter": 0,
    }
    opts, callback = with_progress(opts, nlp, progress, "slow_progress")
    assert callback is not None
    solver = ca.nlpsol("slow", "ipopt", nlp, opts)
    calls = []
    previous = signal.getsignal(signal.SIGINT)

    def handler(signum, frame):
        calls.append(signum)
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    try:

        def press():
            while callback.iterations < 20:
                time.sleep(0.001)
            iterations_at_signal.append(callback.iterations)
            os.kill(os.getpid(), signal.SIGINT)

        threading.Thread(target=press, daemon=True).start()
        with pytest.raises(KeyboardInterrupt):
            with interrupts_at_iterations(callback):
                solver(x0=np.full(400, -1.2))
        assert calls == [signal.SIGINT]  # the previous handler heard it, once
        assert signal.getsignal(signal.SIGINT) is handler  # and is back
        assert callback.pending.is_set() and callback.interrupted
        # stopped within two iterations of the signal
        assert callback.iterations <= iterations_at_signal[0] + 2
    finally:
        signal.signal(signal.SIGINT, previous)
