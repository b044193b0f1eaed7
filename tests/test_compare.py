"""The comparison example runs end to end on a tiny budget and writes its logs, panels and table."""

import csv
import json
import subprocess
import sys
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "compare_algorithms.py"


def test_compare_smoke_run(tmp_path):
    # 2 algorithms, 1 seed, 150 steps in 50-step episodes; DroQ learns (UTD 20) over the last 75 steps
    out = tmp_path / "cmp"
    result = subprocess.run(
        [sys.executable, str(EXAMPLE), "--algos", "crossq", "droq", "--seeds", "0", "--steps", "150",
         "--learning-starts", "75", "--episode-steps", "50", "--out", str(out)],
        capture_output=True, text=True, timeout=400, check=False, env={"OMP_NUM_THREADS": "1", "PATH": ""},
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
    assert (out / "comparison.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = (out / "comparison.md").read_text()
    assert "| CrossQ | 1 | 1 |" in table and "| DroQ | 20 | 1 |" in table
    assert table in result.stdout
    for algo in ("crossq", "droq"):
        with open(out / f"{algo}_s0" / "progress.csv", newline="") as f:
            rows = [r for r in csv.DictReader(f) if r["rollout/ep_rew_mean"]]
        assert [int(float(r["time/total_timesteps"])) for r in rows] == [50, 100, 150]  # a dump per episode
        assert [float(r["rollout/ep_len_mean"]) for r in rows] == [50, 50, 50]
        for r in rows:
            assert float(r["locomotion/action_rate"]) > 0  # random actions in the warm-up change a lot
            assert 0 <= float(r["locomotion/falls"]) <= 3
            assert float(r["time/wall_clock_s"]) > 0
        assert float(rows[-1]["time/wall_clock_s"]) > float(rows[0]["time/wall_clock_s"])
    # DroQ's 20 updates per env step after the warm-up show in its logs: the last dump (at step 150, before
    # that step's update) follows the updates of steps 76 to 149
    with open(out / "droq_s0" / "progress.csv", newline="") as f:
        last = list(csv.DictReader(f))[-1]
    assert int(float(last["train/n_updates"])) == 74 * 20
    settings = json.loads((out / "droq_s0" / "run.json").read_text())
    assert settings["learning_starts"] == 75 and settings["steps"] == 150 and settings["episode_steps"] == 50
    for r in rows:
        assert 0 < float(r["time/cpu_s"]) <= float(r["time/wall_clock_s"]) * 2 + 0.5  # one thread, and the env's
    # --report-only redraws from the logs (a run stopped early counts too), with per-algorithm lengths, and
    # takes each run's warm-up from its run.json (the config's 1,000 steps would leave no dump after it)
    (out / "comparison.md").unlink()
    report = subprocess.run(
        [sys.executable, str(EXAMPLE), "--report-only", "--algos", "crossq", "droq", "sac", "--seeds", "0",
         "--clock", "cpu", "--out", str(out)],
        capture_output=True, text=True, timeout=200, check=False, env={"OMP_NUM_THREADS": "1", "PATH": ""},
    )
    assert report.returncode == 0, report.stderr[-3000:]
    assert "sac seed 0: no run" in report.stdout
    table = (out / "comparison.md").read_text()
    assert "| CrossQ | 1 | 1 | 150 |" in table and "| DroQ | 20 | 1 | 150 |" in table
    assert "Time (cpu) to a return of" in table
    # the time per step after the warm-up comes from the dumps at steps 100 and 150 (it was NaN before)
    droq_row = next(line for line in table.splitlines() if line.startswith("| DroQ |")).split(" | ")
    crossq_row = next(line for line in table.splitlines() if line.startswith("| CrossQ |")).split(" | ")
    assert float(droq_row[6]) > 0 and float(crossq_row[6]) > 0
