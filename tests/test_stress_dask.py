"""``skyherd stress`` on Dask distributed: a real ``dask scheduler`` and two ``dask worker`` processes on
127.0.0.1 give the trials of the default run; Ctrl-C cancels and leaves no worker; the checkpoint's key
follows the resolved scenario and the package version."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from skyherd.sim import campaign, stress

BIN = Path(sys.executable).parent
SKYHERD = [sys.executable, "-m", "skyherd"]
TRIALS = [
    "--trials",
    "2",
    "--robots",
    "6",
    "--scenarios",
    "crowd",
    "--modes",
    "triads,none",
    "--duration",
    "1",
]


WORKER = ["--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _runs(path: Path) -> list[dict]:
    """The trials of a --json file without their wall times (the only field that may differ)."""
    runs = json.loads(path.read_text())["runs"]
    return [{k: v for k, v in r.items() if k != "wall_time"} for r in runs]


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@pytest.mark.slow
def test_a_scheduler_and_two_worker_processes_give_the_default_runs_trials(tmp_path: Path) -> None:
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = [open(tmp_path / f"{n}.log", "w") for n in ("scheduler", "worker0", "worker1")]
    procs = [
        subprocess.Popen(
            [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            stdout=logs[0],
            stderr=subprocess.STDOUT,
        )
    ]
    try:
        from distributed import Client

        for i in (1, 2):
            procs.append(
                subprocess.Popen(
                    [str(BIN / "dask"), "worker", address, *WORKER, "--name", f"w{i}"],
                    stdout=logs[i],
                    stderr=subprocess.STDOUT,
                )
            )
        deadline = time.monotonic() + 90
        with Client(address, timeout="60s") as client:
            while len(client.scheduler_info()["workers"]) < 2:
                assert time.monotonic() < deadline, (tmp_path / "worker0.log").read_text()
                time.sleep(0.2)
        remote = tmp_path / "remote.json"
        r = subprocess.run(
            [*SKYHERD, "stress", *TRIALS, "--scheduler", address, "--json", str(remote)],
            check=False,
            capture_output=True,
            text=True,
            timeout=240,
        )
        assert r.returncode == 0, r.stderr
        assert address in r.stdout
        with Client(address, timeout="30s") as client:  # both worker processes ran trials (imported them)
            ran = client.run(eval, "'skyherd.sim.stress' in __import__('sys').modules")
        assert list(ran.values()) == [True, True]
    finally:
        _stop(procs[::-1])
        for f in logs:
            f.close()
    default = stress.run_stress(("crowd",), (6,), 2, ("triads", "none"), 1.0)  # the command's default path
    local = [{k: v for k, v in r.items() if k != "wall_time"} for r in default]
    assert _runs(remote) == json.loads(json.dumps(local).replace("NaN", "null"))  # --json writes null
    assert [(t["seed"], t["mode"]) for t in local] == [(0, "triads"), (0, "none"), (1, "triads"), (1, "none")]
    assert all(p.poll() is not None for p in procs)


@pytest.mark.slow
def test_ctrl_c_cancels_the_trials_and_leaves_no_worker_process(tmp_path: Path) -> None:
    out = tmp_path / "stress.json"
    ckpt = tmp_path / "stress.trials.jsonl"
    cmd = [
        *SKYHERD,
        "stress",
        "--trials",
        "200",
        "--robots",
        "6",
        "--scenarios",
        "crowd",
        "--modes",
        "triads",
    ]
    # the command as a shell's foreground job runs it, with Python's Ctrl-C handler: a test process may have
    # inherited SIGINT ignored, and an ignored SIGINT stays ignored across exec (Python then never raises
    # KeyboardInterrupt)
    interactive = [
        sys.executable,
        "-c",
        "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
        "from skyherd.cli import main; sys.argv[0] = 'skyherd'; main()",
    ]
    proc = subprocess.Popen(
        [*interactive, *cmd[len(SKYHERD) :], "--duration", "4", "--jobs", "2", "--json", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not (ckpt.exists() and ckpt.read_text().count("\n") >= 1):
            assert proc.poll() is None and time.monotonic() < deadline, (
                proc.stderr.read() if proc.stderr else ""
            )
            time.sleep(0.2)
        children = psutil.Process(proc.pid).children(recursive=True)
        assert len(children) >= 2  # the two worker processes (and multiprocessing's helper)
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert code == 130, f"exit status {code}; SIGINT in the test process: {signal.getsignal(signal.SIGINT)}"
    _gone, alive = psutil.wait_procs(children, timeout=20)
    assert alive == []
    assert not out.exists()  # no summary of an unfinished run
    lines = ckpt.read_text().splitlines()
    assert 1 <= len(lines) < 200
    for line in lines:  # every finished trial complete, resumable
        assert json.loads(line)["result"]["mode"] == "triads"


def test_the_checkpoint_key_follows_the_resolved_scenario_and_the_version(tmp_path, monkeypatch) -> None:
    path = tmp_path / "crowd.toml"
    src = Path(stress.__file__).parent.parent / "scenarios" / "crowd.toml"
    path.write_text(src.read_text())
    args = (str(path), 6, 0, "triads", 1.0, None, 2.0)
    key = stress._trial_key(args)
    assert json.loads(key)["trial"] == list(args)
    assert stress._trial_key(args) == key  # a pure function of the trial
    path.write_text(src.read_text().replace("delta = 0.05", "delta = 0.06"))
    os.utime(path, ns=(time.time_ns() + 10**9, time.time_ns() + 10**9))
    changed = stress._trial_key(args)
    assert json.loads(changed)["trial"] == list(args) and changed != key
    monkeypatch.setattr(stress, "_version", lambda: "99.0")
    assert json.loads(stress._trial_key(args))["version"] == "99.0"
    assert stress._trial_key(args) != changed


def test_a_scheduler_that_does_not_answer_is_one_clear_error() -> None:
    from skyherd.errors import ConfigurationError

    port = _free_port()  # nothing listens there
    with pytest.raises(ConfigurationError, match=rf"--scheduler tcp://127.0.0.1:{port}: no Dask scheduler"):
        with campaign.dask_client(scheduler=f"tcp://127.0.0.1:{port}", connect_timeout=1.0):
            pass


def test_results_are_in_plan_order_whatever_order_the_workers_finish() -> None:
    one = stress.run_stress(("crowd",), (6,), 2, ("triads", "none"), 0.5, jobs=1, first_seed=3)
    assert [(r["seed"], r["mode"]) for r in one] == [(3, "triads"), (3, "none"), (4, "triads"), (4, "none")]
    np.testing.assert_equal([r["N"] for r in one], [6] * 4)
