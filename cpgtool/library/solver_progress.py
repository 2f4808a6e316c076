"""Live progress of an IPOPT solve (casadi.nlpsol ``iteration_callback``): the iteration count
and objective every few iterations, and a Ctrl-C that stops the solve at the next iteration.

A Ctrl-C that arrives while CasADi evaluates the problem is swallowed there (CasADi turns it
into a failed evaluation, which IPOPT answers by shortening its step and going on), so the
callback polls the progress callable's ``check`` (where it has one: the command line's
records the Ctrl-C) after every iteration, not only at the iterations it reports. While
IPOPT runs, :func:`interrupts_at_iterations` keeps a Ctrl-C from being raised at all inside
CasADi: it is recorded, and the next iteration's callback stops the solve."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator

import casadi as ca


class IpoptProgress(ca.Callback):
    """Called by IPOPT after every iteration; reports every ``every`` iterations through
    ``progress`` (a callback that may raise KeyboardInterrupt: the solve then stops at once
    and :meth:`reraise` raises it again once the solver has returned)."""

    def __init__(
        self,
        name: str,
        nx: int,
        ng: int,
        np_: int,
        progress: Callable[[str], None],
        every: int = 25,
    ):
        ca.Callback.__init__(self)
        self._sizes = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "lam_p": np_, "f": 1}
        self._progress, self._every = progress, every
        self._check = getattr(progress, "check", None)
        self.iterations = 0
        self.interrupted = False
        self.pending = threading.Event()  # a Ctrl-C recorded by interrupts_at_iterations
        self.construct(name, {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = self._sizes.get(ca.nlpsol_out(i), 0)
        return ca.Sparsity.scalar() if ca.nlpsol_out(i) == "f" else ca.Sparsity.dense(n)

    def eval(self, arg):
        self.iterations += 1
        try:
            if self.pending.is_set():
                raise KeyboardInterrupt
            if self.iterations % self._every == 0:
                self._progress(
                    f"    IPOPT iteration {self.iterations}: objective {float(arg[1]):.6g}"
                )
            elif self._check is not None:
                self._check()
        except KeyboardInterrupt:
            self.interrupted = True
            return [1]  # non-zero: IPOPT stops (User_Requested_Stop)
        return [0]

    def reraise(self) -> None:
        if self.interrupted:
            raise KeyboardInterrupt


@contextlib.contextmanager
def interrupts_at_iterations(callback: IpoptProgress | None) -> Iterator[None]:
    """Within the block (an IPOPT solve), a Ctrl-C only sets ``callback.pending``: raised
    inside a CasADi evaluation it would be swallowed there (a failed evaluation IPOPT answers
    by shortening its step and going on), so it would stop the solve one iteration late; the
    callback stops it at the end of the iteration under way instead. Afterwards the previous
    handler is back and, if a Ctrl-C came, is called with it (the command line records it and
    raises KeyboardInterrupt). Off the main thread, or without a callback: unchanged."""
    previous = signal.getsignal(signal.SIGINT)
    if (
        callback is None
        or threading.current_thread() is not threading.main_thread()
        or not callable(previous)  # ignored, the default, or set outside Python
    ):
        yield
        return
    came: list = []

    def record(signum, frame):
        came.append((signum, frame))
        callback.pending.set()

    signal.signal(signal.SIGINT, record)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if came:
        previous(*came[0])  # the command line's handler: records it, raises
        raise KeyboardInterrupt


def with_progress(
    opts: dict, nlp: dict, progress: Callable[[str], None] | None, name: str
) -> tuple[dict, IpoptProgress | None]:
    """``opts`` plus an iteration callback reporting to ``progress`` (None: unchanged)."""
    if progress is None:
        return opts, None
    nx = nlp["x"].numel()
    ng = nlp["g"].numel() if "g" in nlp else 0
    np_ = nlp["p"].numel() if "p" in nlp else 0
    callback = IpoptProgress(name, nx, ng, np_, progress)
    return {**opts, "iteration_callback": callback}, callback
