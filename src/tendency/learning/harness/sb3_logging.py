"""The SB3 logger of one seed: ``progress.csv`` and ``tb/``, both continued cleanly on resume.

On resume the rows (CSV) and events (TensorBoard) logged after the checkpoint's step are dropped, so a
resumed run's logs equal the uninterrupted run's, without duplicated steps.
"""
from __future__ import annotations

import csv
import pathlib

from stable_baselines3.common.logger import CSVOutputFormat, Logger, TensorBoardOutputFormat
from torch.utils.tensorboard import SummaryWriter

STEP_COLUMN = "time/total_timesteps"


class ResumableCSV(CSVOutputFormat):
    """SB3's CSV writer that, on resume, keeps the rows up to the checkpoint's step and appends."""

    def __init__(self, filename: pathlib.Path, keep_until: int | None) -> None:
        header: list[str] = []
        rows: list[list[str]] = []
        if keep_until is not None and filename.exists():
            with filename.open(newline="") as fh:
                reader = csv.reader(fh)
                header = next(reader, [])
                col = header.index(STEP_COLUMN) if STEP_COLUMN in header else None
                for row in reader:
                    if col is not None and row[col] and float(row[col]) <= keep_until:
                        rows.append(row)
        super().__init__(str(filename))
        if header:
            self.keys = list(header)
            writer = csv.writer(self.file, lineterminator="\n")
            writer.writerow(header)
            writer.writerows(rows)
            self.file.flush()


class ResumableTensorBoard(TensorBoardOutputFormat):
    """SB3's TensorBoard writer; on resume, TensorBoard discards events logged after the checkpoint."""

    def __init__(self, folder: pathlib.Path, purge_step: int | None) -> None:  # noqa: D107 - SB3's, plus purge
        self.writer = SummaryWriter(log_dir=str(folder), purge_step=None if purge_step is None else purge_step + 1)
        self._is_closed = False


def make_logger(seed_dir: pathlib.Path, resume_step: int | None) -> Logger:
    """The logger of ``seed_dir``; ``resume_step`` is the checkpoint's step when resuming, else None."""
    (seed_dir / "tb").mkdir(parents=True, exist_ok=True)
    formats = [ResumableCSV(seed_dir / "progress.csv", resume_step),
               ResumableTensorBoard(seed_dir / "tb", resume_step)]
    return Logger(folder=str(seed_dir), output_formats=formats)
