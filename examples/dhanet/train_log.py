"""Logs of a training run (rank 0): ``log.csv`` (one row per step, fixed columns),
``history.json`` (one record per epoch) and ``notes.txt`` (what the run said about itself,
e.g. the loss terms a data set cannot provide). On resume ``log.csv`` is cut back to the
checkpoint's step and ``history.json`` rewritten from the checkpoint's history, so both
continue exactly as an uninterrupted run writes them."""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .files import DataFileError

__all__ = ["RunLogger"]


class RunLogger:
    """Step rows, epoch records and notes of one run folder.

    Args:
        out: the run folder.
        columns: the ``log.csv`` columns (every row has them; missing values are empty).
        resume_step: the checkpoint's ``global_step`` when resuming (``None``: a new run,
            any earlier logs are removed).
        history: the epoch records so far (the checkpoint's on resume).

    Raises:
        DataFileError: on resume, a ``log.csv`` that cannot be parsed, has other columns, or
            lacks one of the rows ``1..resume_step``.
    """

    def __init__(
        self,
        out: Path,
        columns: Sequence[str],
        resume_step: int | None,
        history: list[dict[str, Any]],
    ) -> None:
        self.csv_path, self.json_path = out / "log.csv", out / "history.json"
        self.notes_path = out / "notes.txt"
        self.columns = list(columns)
        self.history = history
        if resume_step is None:
            for p in (self.csv_path, self.json_path, self.notes_path):
                p.unlink(missing_ok=True)
        else:
            self._cut(resume_step)
            self._write_history()
        if not self.csv_path.exists():
            with self.csv_path.open("w", newline="") as f:
                csv.DictWriter(f, fieldnames=self.columns).writeheader()

    def _cut(self, step: int) -> None:
        """Keep rows ``1..step`` of ``log.csv`` (they must all be there, in order)."""
        if not self.csv_path.is_file():
            if step == 0:
                return
            raise DataFileError(
                self.csv_path, f"missing while resuming at step {step}", kind="training log"
            )
        try:
            with self.csv_path.open(newline="", encoding="utf-8") as f:
                reader = csv.DictReader(f)
                header = list(reader.fieldnames or [])
                rows = []
                for r in reader:
                    if int(r["step"]) > step:
                        break
                    rows.append(r)
        except (csv.Error, ValueError, KeyError, TypeError, UnicodeDecodeError) as err:
            raise DataFileError(
                self.csv_path,
                f"cannot be parsed ({type(err).__name__}: {err})",
                kind="training log",
            ) from err
        if header != self.columns:
            raise DataFileError(
                self.csv_path,
                f"has the columns {header}, this run writes {self.columns}",
                kind="training log",
            )
        broken = [r["step"] for r in rows if None in r or any(v is None for v in r.values())]
        if broken:
            raise DataFileError(
                self.csv_path,
                f"rows {broken[:5]} are incomplete or have extra values",
                kind="training log",
            )
        if [int(r["step"]) for r in rows] != list(range(1, step + 1)):
            raise DataFileError(
                self.csv_path,
                f"lacks some of the rows 1..{step} the checkpoint has trained",
                kind="training log",
            )
        tmp = self.csv_path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.columns)
            w.writeheader()
            w.writerows(rows)
        os.replace(tmp, self.csv_path)

    def step(self, row: dict[str, Any]) -> None:
        """Append one row (values of other columns are ignored, missing ones left empty)."""
        with self.csv_path.open("a", newline="") as f:
            csv.DictWriter(f, fieldnames=self.columns, extrasaction="ignore").writerow(row)

    def epoch(self, record: dict[str, Any]) -> None:
        """Append one epoch record and rewrite ``history.json`` atomically."""
        self.history.append(record)
        self._write_history()

    def _write_history(self) -> None:
        tmp = self.json_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(self.history, indent=1))
        os.replace(tmp, self.json_path)

    def note(self, text: str) -> None:
        """Print ``[train] text`` and append it to ``notes.txt``."""
        print(f"[train] {text}", flush=True)
        with self.notes_path.open("a") as f:
            f.write(text + "\n")
