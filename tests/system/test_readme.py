"""Every `sling` command the README shows, run as a user types it (text output
unless it asks for JSON), from a working directory of its own with the shipped
config/: each must end with the exit its outcome calls for, without a traceback,
and make the files it names."""
from __future__ import annotations

import json
import re
import shlex
import subprocess

import pytest

from tests.conftest import ROOT
from tests.processes import SLING, starved

README = (ROOT / "README.md").read_text()
BLOCKS = re.findall(r"```bash\n(.*?)```", README, flags=re.S)
COMMANDS = [line.split("#")[0].strip() for block in BLOCKS for line in block.splitlines()
            if re.match(r"(\.venv/bin/)?sling ", line.strip().split("&& ")[-1])]
# the setup line's last part is the main job
COMMANDS = [c.split("&& ")[-1].removeprefix(".venv/bin/") for c in COMMANDS]
EXITS = {  # what the README says each ends with
    "--tension-trip 1.5 --trip-action hold": {1},  # tripped, the sling held
    # complete; degraded, or tripped on a silent controller, when the machine makes
    # commands late (the outcome must say which)
    "--mode realtime": {0, 1, 4},
    # complete; degraded when a shared host starves the loop of its deadlines (once in
    # CI: the hub 1.9 % short of its final rate at the schedule's end), or failed when
    # the starved drives then let the hub drift in the post-mission hold (once in CI:
    # 6.05 -> 6.16 rad/s, 2.1 % of states late, 4 watchdog holds), or tripped on
    # whichever envelope the late commands and the watchdog's holds took the sling
    # past (seen: a silent controller, 0.032 s at 5.5 % late; the tether angle, 1.73
    # rad at 2.6 %; the tracking error, 0.101 at 18 %): the run's own report must name
    # the starvation and what it led to (HIL_STARVED)
    "--mode hil": {0, 1, 4, 5},
}
HIL_STARVED = (1, 5)
OUTCOMES = {0: ("complete",), 1: ("tripped", "aborted"), 4: ("degraded",)}


def test_the_readme_shows_the_commands_this_test_runs():
    assert "sling run --config config/paper_fig4.yaml" in COMMANDS  # the main job
    assert any(c.startswith("sling report") for c in COMMANDS)
    assert len(COMMANDS) >= 10


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    work = tmp_path_factory.mktemp("readme")
    (work / "config").symlink_to(ROOT / "config")
    return work


@pytest.mark.parametrize("command", sorted(COMMANDS, key=lambda c: "report" in c))
def test_readme_command(command, workdir):
    args = shlex.split(command)[1:]
    if args[0] == "report":  # it reports on the newest run: one made by a run above
        assert any((workdir / "runs").iterdir()), "no run directory to report on"
    out = subprocess.run([SLING, *args], cwd=workdir, capture_output=True, text=True,
                         timeout=300)
    want = next((codes for key, codes in EXITS.items() if key in command), {0})
    assert out.returncode in want, (out.returncode, out.stdout[-1500:], out.stderr[-1500:])
    assert "Traceback" not in out.stderr
    if "--mode hil" in command and out.returncode in HIL_STARVED:
        newest = sorted((workdir / "runs").iterdir())[-1]
        summary = json.loads((newest / "summary.json").read_text())
        violations = summary.get("violations", [])
        assert starved(summary) and summary["outcome"] in ("tripped", "failed"), (
            out.returncode, violations, summary.get("timing"), summary.get("drives"))
        assert any(v.startswith("deadline misses") for v in violations) \
            or int((summary.get("drives") or {}).get("watchdog_events", 0)) > 0, violations
        led_to = [v for v in violations if not v.startswith("deadline misses")]
        assert led_to or summary.get("error"), violations  # and what it led to
        return  # (the host's doing, its report says so)
    assert out.stdout.strip()
    if "--json" in args:
        assert "error" not in json.loads(out.stdout)
    for flag in ("--plot", "--csv"):
        if flag in args:
            assert (workdir / args[args.index(flag) + 1]).stat().st_size > 0
    if args[0] == "run" and "--json" not in args:
        assert any(f"outcome {word}" in out.stdout for word in OUTCOMES[out.returncode])
        assert "run directory" in out.stdout
    if "--trip-action hold" in command:
        assert "outcome tripped" in out.stdout and "(NOT COMPLETED)" in out.stdout
        assert "sling held: winch stopped, hub at " in out.stdout
    if args[0] == "report":  # written into the newest run's directory
        newest = sorted(d for d in (workdir / "runs").iterdir() if (d / "bag").is_dir())[-1]
        assert (newest / "report").is_dir() and str(newest.name) in out.stdout
