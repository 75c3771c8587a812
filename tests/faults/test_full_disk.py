"""The run directory's filesystem fills up mid-mission (a 256 kB tmpfs, where this
machine lets the tests mount one): the run ends `failed`, exit 5, with its JSON
printed and the drivers left holding, judged from their own states."""
from __future__ import annotations

import json
import subprocess
import time

import pytest

from sling_ros.nodes import RECORDER
from tests.processes import (Probe, assert_held, drivers, end, explicit_domain,
                             sling_command)


@pytest.fixture
def small_disk(tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(disk)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {mounted.stderr.strip()}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


def test_a_full_disk_fails_the_run_with_the_plant_safe_and_the_json_printed(tmp_path,
                                                                             small_disk):
    domain = explicit_domain()
    with drivers(tmp_path, domain), Probe(domain) as probe:
        run = subprocess.Popen(sling_command("lab_ideal", "--mode", "drivers", "--domain",
                                             str(domain), "--command-timeout", "0.5",
                                             "--runs-dir", str(small_disk / "runs")),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            out, err = run.communicate(timeout=90)
        finally:
            end(run)
        assert out, err
        result = json.loads(out)
        assert run.returncode == 5 and result["outcome"] == "failed", (
            result.get("outcome"), result.get("error"), result.get("violations"),
            result.get("timing"), err[-2000:])
        assert RECORDER.executable in result["error"]  # the recorder, out of space, ended
        assert result["node_exit_codes"][RECORDER.executable] != 0
        assert result["drivers_hold"]["why_not"] is None
        assert not result["completed"]
        gone = time.monotonic()
        probe.spin_for(1.5)
        assert_held(probe.since(gone + 0.3))
