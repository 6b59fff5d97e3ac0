"""TensorBoard events of one seed, appended as it runs, so that ``tensorboard --logdir RUN``
shows a run live.

Every epoch adds its training scalars, every evaluation its competences and the agent's
scalars, each with the wall time at which it was measured; the events are derived from the
records (the values are the records'). A seed resumed from a checkpoint at epoch ``c`` starts
a new file with a ``SessionLog.START`` at step ``c + 1``: TensorBoard then drops what the
interrupted session wrote after its checkpoint (those epochs are run again), so no event is
shown twice.
"""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path
from typing import IO, Any

#: how event files are named (TensorBoard reads only these)
EVENT_FILE_PREFIX = "events.out.tfevents."


class SeedEvents:
    """The event file of one seed's session, appended epoch by epoch.

    :param path: the seed's folder (``tb/<system>/seed_<kkk>/``).
    :param records: the seed's records so far (a resumed seed's, from its checkpoint).
    """

    def __init__(self, path: Path, records: dict[str, Any]) -> None:
        # TensorBoard's own protos and record framing, written in this thread: its
        # EventFileWriter hands every event to a writer thread through a queue of 10, and
        # that handoff cost more than the rest of the seed's bookkeeping together.
        from tensorboard.compat.proto.event_pb2 import Event, SessionLog, SourceMetadata
        from tensorboard.compat.proto.summary_pb2 import Summary
        from tensorboard.summary.writer.record_writer import RecordWriter

        self._event, self._summary = Event, Summary
        path.mkdir(parents=True, exist_ok=True)
        epochs_done = int(records["epochs_done"])
        earlier = sorted(path.glob(f"{EVENT_FILE_PREFIX}*"))
        if not epochs_done:  # a seed run again from its start: nothing earlier is kept
            for old in earlier:
                old.unlink(missing_ok=True)
            earlier = []
        now = time.time()
        # the session count keeps names apart (and in order) within one second
        name = f"{EVENT_FILE_PREFIX}{int(now):010d}.{platform.node()}.{os.getpid()}.{len(earlier)}"
        self._file: IO[bytes] = open(path / name, "wb")
        self._writer = RecordWriter(self._file)
        source = SourceMetadata(writer="tensorboard.summary.writer.event_file_writer")
        self._write(Event(wall_time=now, file_version="brain.Event:2", source_metadata=source))
        if earlier:
            # what the last session wrote up to its checkpoint stays; anything after it goes
            start = SessionLog(status=SessionLog.START)
            self._write(Event(wall_time=now, step=epochs_done + 1, session_log=start))
            self._epochs, self._evals = epochs_done, len(records["evals"])
        else:  # a fresh seed, or a resumed one without earlier events: all from the records
            self._epochs = self._evals = 0
        self.update(records)

    def _write(self, event: Any) -> None:
        self._writer.write(event.SerializeToString())

    def _scalar(self, tag: str, value: float, step: int, wall_time: float) -> None:
        summary = self._summary(value=[self._summary.Value(tag=tag, simple_value=float(value))])
        self._write(self._event(wall_time=wall_time, step=step, summary=summary))

    def update(self, records: dict[str, Any]) -> None:
        """Append what ``records`` holds beyond what was written (the epochs and evaluations
        since the last call), stamped now, and flush it for a reader."""
        now = time.time()
        buttons = records["buttons"]
        train = records["train"]
        for epoch in range(self._epochs, len(train["success"])):
            goals, successes = train["goal"][epoch], train["success"][epoch]
            self._scalar("charts/train_success", sum(successes) / len(successes), epoch + 1, now)
            for b, button in enumerate(buttons):
                self._scalar(f"selection/{button}", goals.count(b), epoch + 1, now)
        for evaluation in records["evals"][self._evals :]:
            epoch = evaluation["epoch"]
            self._scalar("competence/task", evaluation["task_competence"], epoch, now)
            self._scalar("competence/skill", evaluation["skill_competence"], epoch, now)
            for button, task, skill in zip(
                buttons, evaluation["task"], evaluation["skill"], strict=True
            ):
                self._scalar(f"competence_task/{button}", task, epoch, now)
                self._scalar(f"competence_skill/{button}", skill, epoch, now)
            for tag, value in evaluation["scalars"].items():
                self._scalar(tag, value, epoch, now)
        self._epochs, self._evals = len(train["success"]), len(records["evals"])
        self._file.flush()

    def close(self) -> None:
        self._file.close()
