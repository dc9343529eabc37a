"""A lake study kept in a folder (`voyageur lake study`, the benchmark): the spec, one JSON file
per finished lake written atomically, and the results once every lake is done. Run again on
the same folder, it resumes: finished lakes are read back, not redone."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from server.lake_studies.outlines import Lake
from server.lake_studies.results import (
    lakes_geojson,
    study_csv,
    study_figure,
    study_parquet,
    study_rows,
    study_summary,
)
from server.lake_studies.spec import LakeStudySpec
from shared.errors import ConfigError

__all__ = ["StudyFolder"]


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())  # on disk before it takes the name: a crash leaves old or new
    os.replace(tmp, path)


class StudyFolder:
    def __init__(self, folder: Path, spec: LakeStudySpec) -> None:
        self.folder = folder
        self.spec = spec
        self.lakes_dir = folder / "lakes"
        self.lakes_dir.mkdir(parents=True, exist_ok=True)
        spec_file = folder / "spec.json"
        wanted = spec.model_dump(mode="json")
        if spec_file.exists():
            if json.loads(spec_file.read_text(encoding="utf-8")) != wanted:
                raise ConfigError(
                    f"{folder} holds a study with other settings (its spec.json); give another "
                    "--out-dir, or delete the folder to start again"
                )
        else:
            _write(spec_file, json.dumps(wanted, indent=1) + "\n")

    def _file(self, index: int) -> Path:
        return self.lakes_dir / f"lake-{index:04d}.json"

    def done(self) -> dict[int, dict[str, Any]]:
        """The lakes finished so far, by index."""
        found = {}
        for path in sorted(self.lakes_dir.glob("lake-*.json")):
            lake = json.loads(path.read_text(encoding="utf-8"))
            found[int(lake["index"])] = lake
        return found

    def todo(self, lakes: list[Lake]) -> list[Lake]:
        done = self.done()
        return [lake for lake in lakes if lake.index not in done]

    def record(self, result: dict[str, Any]) -> None:
        """Keep a finished lake: its policies beside each set's instance.json, the rest in
        lakes/lake-NNNN.json."""
        for entry in result.get("sets", []):
            stored = entry.pop("stored", None)
            if stored is not None and result.get("folder"):
                set_dir = Path(result["folder"]) / f"set-{entry['set']}"
                _write(set_dir / "policy.json", json.dumps(stored["policy"]) + "\n")
        _write(self._file(int(result["index"])), json.dumps(result, default=str) + "\n")

    def finish(self, total: int) -> dict[str, Any]:
        """Write study.csv, study.parquet, study.png, lakes.geojson and summary.json."""
        lakes = list(self.done().values())
        rows = study_rows(lakes)
        summary = study_summary(lakes, total)
        _write(self.folder / "study.csv", study_csv(rows))
        if rows:
            study_parquet(rows, self.folder / "study.parquet")
            study_figure(rows, self.folder / "study.png", _title(summary))
        _write(self.folder / "lakes.geojson", json.dumps(lakes_geojson(lakes)) + "\n")
        _write(self.folder / "summary.json", json.dumps(summary, indent=1) + "\n")
        return summary


def _title(summary: dict[str, Any]) -> str:
    return (
        f"{summary['lakes_done']} lakes, {summary['instances']} target sets "
        f"({summary['lakes_failed']} lakes failed)"
    )
