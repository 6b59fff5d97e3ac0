"""Seeds trained as a batch: the seeds of one system run as threads of one process, and
each of their gradient steps waits until every live seed has asked for one (or ended); the
steps then run as one batched call.

A seed is still its own experiment: the batched call computes each seed's step from that
seed's parameters, minibatch and noise only (``torch.func.vmap``), so a seed's numbers are
the same alone and in a batch (``tests/test_torchrl_sac.py``). Who is in the batch changes
only the speed. A thread that is not a member (a seed run alone, an isolated agent, a check)
has its step run at once, as a batch of one.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Hashable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

#: a batched step: the requests of several seeds in, one result per request out (same order)
BatchedStep = Callable[[Sequence[Any]], Sequence[Any]]


@dataclass
class _Request:
    step: BatchedStep
    item: Any
    result: Any = None
    error: BaseException | None = None
    done: bool = False


@dataclass
class SeedBatcher:
    """Collects the gradient steps of the member threads and runs them together.

    Requests are grouped by ``key`` (the same batched function over the same shapes); when
    every member is waiting, each group runs as one call, in the order of its first request.
    """

    _lock: threading.Condition = field(default_factory=threading.Condition)
    _members: set[int] = field(default_factory=set)
    _waiting: dict[int, tuple[Hashable, _Request]] = field(default_factory=dict)
    #: how many batched calls ran, and how many requests they held (for the bench)
    calls: int = 0
    requests: int = 0

    @contextmanager
    def member(self) -> Iterator[None]:
        """The calling thread's seed is in the batch until the block ends."""
        ident = threading.get_ident()
        with self._lock:
            self._members.add(ident)
        try:
            yield
        finally:
            with self._lock:
                self._members.discard(ident)
                self._run_if_all_waiting()

    def run(self, key: Hashable, step: BatchedStep, item: Any) -> Any:
        """``step([item])[0]``, batched with the other members' requests of the same key.

        :raises BaseException: what the batched call raised, in every seed that was in it.
        """
        ident = threading.get_ident()
        with self._lock:
            if ident not in self._members:
                self.calls, self.requests = self.calls + 1, self.requests + 1
                return step([item])[0]
            request = _Request(step, item)
            self._waiting[ident] = (key, request)
            self._run_if_all_waiting()
            while not request.done:
                self._lock.wait()
        if request.error is not None:
            raise request.error
        return request.result

    def _run_if_all_waiting(self) -> None:
        """Under the lock: run every waiting group when no member is still running."""
        if not self._waiting or len(self._waiting) < len(self._members):
            return
        groups: dict[Hashable, list[_Request]] = {}
        for key, request in self._waiting.values():
            groups.setdefault(key, []).append(request)
        self._waiting.clear()
        for requests in groups.values():
            try:
                results = requests[0].step([r.item for r in requests])
                for request, result in zip(requests, results, strict=True):
                    request.result = result
            except BaseException as error:  # every seed of the call sees the failure
                for request in requests:
                    request.error = error
            for request in requests:
                request.done = True
            self.calls += 1
            self.requests += len(requests)
        self._lock.notify_all()


#: the process's batcher: the runner makes the threads of one job its members
BATCHER = SeedBatcher()
