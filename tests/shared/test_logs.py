"""One logging configuration: readable lines at a terminal, JSON lines on the boat."""

from __future__ import annotations

import json
import logging

import pytest

from shared.logs import configure
from shared.messages import LogLine
from tests.fixtures.cli import voyageur


@pytest.fixture(autouse=True)
def _restore_logging():
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    root.handlers[:] = handlers
    root.setLevel(level)


def test_the_boat_logs_json_lines_and_the_desk_readable_ones(capsys):
    configure("info", json_lines=True)
    logging.getLogger("onboard.nodes.atom").info("sailing leg %s", "0-1")
    logging.getLogger("onboard.nodes.atom").debug("not at info")
    (line,) = capsys.readouterr().err.splitlines()
    parsed = LogLine.model_validate(json.loads(line))
    assert (parsed.level, parsed.logger, parsed.message) == (
        "INFO",
        "onboard.nodes.atom",
        "sailing leg 0-1",
    )
    configure("debug")  # again: replaces the handler, never adds a second
    logging.getLogger("server").debug("claimed job %d", 4)
    (line,) = capsys.readouterr().err.splitlines()
    assert line.endswith("DEBUG   server: claimed job 4")


def test_a_bad_log_level_is_named():
    with pytest.raises(ValueError, match="log level 'loud': choose one of debug, info"):
        configure("loud")
    run = voyageur("--log-level", "loud", "plan", "example", "--out", "x.json")
    assert run.returncode == 2 and "log level 'loud'" in run.stderr
