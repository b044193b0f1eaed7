"""benchmarks/paper_sim.py runs end to end on a tiny budget and writes its report."""

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "paper_sim.py"
ENV = "HoneyBadger-TrackXY-CPG-v0"


def test_paper_sim_smoke(tmp_path):
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "--envs", ENV, "--seeds", "0", "--steps", "150",
         "--learning-starts", "100", "--out", str(tmp_path)], capture_output=True, text=True, timeout=300, check=False)
    assert result.returncode == 0, result.stderr[-2000:]
    report = (tmp_path / "sim_results.md").read_text()
    assert f"| `{ENV}` | 1 | 150 |" in report and "tracks both directions" in report
    assert "yaw drift (deg)" in report
    assert (tmp_path / f"sim_{ENV}_curve.png").read_bytes()[:4] == b"\x89PNG"
    assert '"episodes": 8' in result.stdout  # TrackXY is evaluated on the 8 compass directions
    run = json.loads((tmp_path / "runs" / f"{ENV}_s0.json").read_text())
    assert len(run["per_command"]) == 8 and 0.0 <= run["yaw_drift_deg"] <= 180.0
    assert run["train_steps"] == 150 and run["falls_during_training"] <= run["training_episodes"]
    # the report is rebuilt from the kept runs alone
    (tmp_path / "sim_results.md").unlink()
    again = subprocess.run([sys.executable, str(SCRIPT), "--report-only", "--out", str(tmp_path)],
                           capture_output=True, text=True, timeout=120, check=False)
    assert again.returncode == 0, again.stderr[-2000:]
    assert (tmp_path / "sim_results.md").read_text() == report
