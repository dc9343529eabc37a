"""The command line as other tools use it: JSON on stdout, clear errors, exit codes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.fixtures.cli import voyageur, voyageur_process
from tests.fixtures.instances import CASES_DIR

CASE = CASES_DIR / "sparse_2.json"


def test_plan_solve_prints_only_json_and_writes_the_policy(tmp_path):
    out = tmp_path / "policy.json"
    run = voyageur("plan", "solve", str(CASE), "--out", str(out), "--time-limit-s", "60")
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    for key in ("status", "expected_cost", "lower_bound", "contingencies", "depth", "seconds"):
        assert key in summary
    assert summary["status"] == "exact"
    reference = json.loads(CASE.read_text())["reference"]["optimal_expected_cost"]
    assert summary["expected_cost"] == pytest.approx(reference, rel=1e-6)
    policy = json.loads(out.read_text())
    assert policy["expected_cost"] == pytest.approx(reference, rel=1e-6)
    assert "root" in policy and "statistics" in policy
    check = voyageur("plan", "check", str(CASE), str(out))
    assert check.returncode == 0, check.stderr
    checked = json.loads(check.stdout)
    assert checked["valid"] and checked["expected_cost"] == pytest.approx(reference, rel=1e-6)


def test_plan_solve_keeps_every_branch_within_a_battery_budget(tmp_path):
    lake = tmp_path / "lake.json"
    assert voyageur("plan", "example", "--out", str(lake)).returncode == 0
    # 500 Wh at 15 Wh/km: 33.3 km, short of the unconstrained plan's longest branch.
    run = voyageur(
        "plan", "solve", str(lake), "--budget-wh", "500", "--out", str(tmp_path / "p.json")
    )
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    assert summary["status"] == "exact" and summary["budget_m"] == pytest.approx(33333.33, abs=0.01)
    assert summary["longest_branch_m"] <= summary["budget_m"] and 0.9 < summary["coverage"] < 1
    assert "visits 94.2 % of the reachable targets" in summary["message"]
    assert "note: every branch within 33333.3 m" in run.stderr  # said, not only printed
    # The policy checks out under its budget, and not as a full PCCTP policy (targets left).
    policy = str(tmp_path / "p.json")
    checked = voyageur("plan", "check", str(lake), policy, "--budget-m", "33333.34")
    assert checked.returncode == 0, checked.stderr
    assert json.loads(checked.stdout)["longest_walk_m"] == pytest.approx(
        summary["longest_branch_m"]
    )
    strict = voyageur("plan", "check", str(lake), policy)
    assert strict.returncode == 2 and "reachable targets unvisited" in strict.stderr
    over = voyageur("plan", "check", str(lake), policy, "--budget-m", "20000")
    assert over.returncode == 2 and "over the budget of 20000 m" in over.stderr
    both = voyageur("plan", "solve", str(lake), "--budget-wh", "5", "--budget-m", "5")
    assert both.returncode == 2 and "give one of --budget-m and --budget-wh" in both.stderr


def test_plan_compare_reports_every_method():
    run = voyageur("plan", "compare", str(CASE))
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    reference = json.loads(CASE.read_text())["reference"]
    assert result["privileged"]["expected_cost"] == pytest.approx(
        reference["privileged_expected_cost"], rel=1e-6
    )
    for method in ("pcctp", "greedy", "tsp", "cr"):
        assert result[method]["expected_regret"] >= -1e-6
        assert result[method]["expected_cost"] >= result["pcctp"]["expected_cost"] - 1e-6


def test_bad_instance_is_one_clear_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(
        json.dumps(
            {
                "nodes": [{"id": 0}],
                "edges": [{"u": 0, "v": 3, "cost": 1}],
                "start": 0,
                "targets": [],
            }
        )
    )
    run = voyageur("plan", "solve", str(bad))
    assert run.returncode == 2
    assert run.stdout == ""
    assert "edges[0].v: node 3 is not in nodes" in run.stderr
    assert "Traceback" not in run.stderr
    missing = voyageur("plan", "solve", str(tmp_path / "nope.json"))
    assert missing.returncode == 2 and "no such instance file" in missing.stderr


def test_demo_runs_satellite_scenes_to_policy(tmp_path):
    run = voyageur("demo", "--out-dir", str(tmp_path))
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    assert result["expected_cost"] > 0 and result["contingencies"] >= 2
    assert result["comparison"]["status"] == "exact"
    # The demo lake shows why PCCTP exists (every method once tied on it): whether the strait
    # is dry decides the order, and the policy sails several percent less than any baseline.
    pcctp = result["comparison"]["pcctp"]["expected_cost"]
    for baseline in ("greedy", "tsp", "cr"):
        assert pcctp < 0.97 * result["comparison"][baseline]["expected_cost"], baseline
    for name in ("water_probability.tif", "instance.json", "graph.geojson", "policy.json"):
        assert (tmp_path / name).exists(), name
    for name in ("water_probability.png", "graph.png", "policy.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name


def test_demo_on_the_bundled_example(tmp_path):
    run = voyageur("demo", "--example", "--out-dir", str(tmp_path))
    assert run.returncode == 0, run.stderr
    reference = json.loads((CASES_DIR / "lake_3.json").read_text())["reference"]
    assert json.loads(run.stdout)["expected_cost"] == pytest.approx(
        reference["optimal_expected_cost"], rel=1e-6
    )


def test_bench_runs_a_small_suite(tmp_path):
    run = voyageur(
        "bench",
        "planner",
        "--per-cell",
        "1",
        "--max-edges",
        "3",
        "--max-targets",
        "3",
        "--out-dir",
        str(tmp_path),
    )
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    assert summary["instances"] == 3 * 2
    assert summary["dp_checked"] == summary["dp_agree"] == 6
    assert (tmp_path / "solve_times.png").exists()
    assert (tmp_path / "records.json").exists()


def test_help_reads_well():
    run = voyageur("plan", "--help")
    assert run.returncode == 0
    for command in ("solve", "compare", "check", "example", "study"):
        assert command in run.stdout


def test_help_shows_every_word_of_every_command_and_option_description(monkeypatch):
    """Help is rendered as Markdown: under Typer's default Rich markup, a description's
    "[train, loo: 1 and 1.2; eval, bench: the model's own]" was taken for a style and
    vanished from `voyageur perception eval --help`."""
    import re
    from collections import Counter

    from typer.testing import CliRunner

    from voyageur.cli import app, every_command

    monkeypatch.setenv("COLUMNS", "250")
    monkeypatch.setenv("TERMINAL_WIDTH", "250")

    def words(text: str) -> Counter[str]:
        return Counter(re.findall(r"[A-Za-z]+", text))

    def commands(group, path: list[str]) -> list:
        found = [(path, group)]
        for name, sub in getattr(group, "commands", {}).items():
            found += commands(sub, [*path, name])
        return found

    runner = CliRunner()
    lost = {}
    for path, command in commands(every_command(), []):
        written = " ".join(
            [command.help or ""] + [getattr(p, "help", None) or "" for p in command.params]
        )
        shown = runner.invoke(app, [*path, "--help"], prog_name="voyageur").output
        missing = words(written) - words(shown)
        if missing:
            lost[" ".join(path) or "voyageur"] = sorted(missing)
    assert not lost, f"words of the descriptions missing from --help: {lost}"


def test_the_program_starts_and_names_its_errors():
    """The installed program itself: its help, a user error's one line and exit status 2."""
    helped = voyageur_process("--help")
    assert helped.returncode == 0, helped.stderr
    for group in ("demo", "plan", "lake", "server", "onboard", "sim", "bench", "perception"):
        assert group in helped.stdout
    failed = voyageur_process("plan", "solve", "no-such-instance.json")
    assert failed.returncode == 2
    assert failed.stderr.startswith("error:") and "Traceback" not in failed.stderr


def test_help_and_plan_solve_load_no_group_they_do_not_use():
    """`voyageur --help` imports no command group; `plan solve` none of the server's, the
    boat's or the learner's libraries (what made the command take seconds to start)."""
    probe = (
        "import sys\n"
        "from voyageur.cli import main\n"
        "try:\n"
        "    main(sys.argv[1:])\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = ('sqlalchemy', 'torch', 'osqp', 'fastapi', 'zenoh', 'cv2', 'rasterio', "
        "'distributed', 'voyageur.commands')\n"
        "print(sorted({m.split('.')[0] if not m.startswith('voyageur') else m "
        "for m in sys.modules if m.startswith(heavy)}), file=sys.stderr)\n"
    )

    def loaded(*args: str) -> str:
        run = subprocess.run(
            [sys.executable, "-c", probe, *args], capture_output=True, text=True, check=False
        )
        return run.stderr.strip().splitlines()[-1]

    assert loaded("--help") == "[]"
    solved = loaded("plan", "solve", str(CASE))
    assert solved == "['voyageur.commands', 'voyageur.commands.plan']"


def test_each_boat_process_takes_only_its_own_options():
    """`onboard atom|jetson|laptop|sim`: one command per computer, each with its own flags
    (one `run --role` once took all 27 options for all four)."""
    own = {  # options that one role alone takes
        "atom": {"--gps"},
        "jetson": {"--camera", "--ping360", "--model"},
        "laptop": {"--execution"},
        "sim": {"--speedup", "--hidden-rocks"},
    }
    shown = {role: set(voyageur("onboard", role, "--help").stdout.split()) for role in own}
    for role, options in own.items():
        assert options <= shown[role], role
        for other, theirs in own.items():
            assert other == role or not theirs & shown[role], (role, theirs & shown[role])


def test_a_command_whose_extra_is_not_installed_names_the_extra(monkeypatch):
    """A boat installed with `[boat]` has no FastAPI: `voyageur server serve` says which
    extra to install instead of a traceback."""
    import builtins

    real_import = builtins.__import__

    def without_fastapi(name, *args, **kwargs):
        if name.split(".")[0] in {"fastapi", "uvicorn"}:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name.split(".")[0])
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", without_fastapi)
    run = voyageur("server", "serve", "--port", "1")
    assert run.returncode == 2, run.stderr
    assert "`voyageur server` needs uvicorn, which is not installed" in run.stderr
    assert "pip install 'voyageur[server]'" in run.stderr
