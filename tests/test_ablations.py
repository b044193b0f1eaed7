"""benchmarks/ablations.py: the training curves and the table it draws the paper's ablations from."""

import json

import numpy as np
import pytest


def _run(seed, episodes, vx=0.5, drift=10.0):
    return {"env": "HoneyBadger-TrackX-JTP-v0", "seed": seed, "train_steps": 1000, "mean_vx": vx,
            "yaw_drift_deg": drift, "falls_during_training": sum(e["fell"] for e in episodes),
            "episodes_log": episodes}


def _episode(step, ret, fell):
    return {"step": step, "return": ret, "fell": fell}


def test_curves_average_the_returns_per_bin_and_the_falls_over_seeds(load_benchmark):
    bench = load_benchmark("ablations")
    runs = [_run(0, [_episode(200, 10.0, True), _episode(600, 30.0, False), _episode(1000, 50.0, False)]),
            _run(1, [_episode(450, 20.0, True), _episode(900, 40.0, True)])]
    curves = bench.training_curves(runs, 1000, 500)
    np.testing.assert_array_equal(curves["bins"], [500, 1000])
    # bin 1 (steps 1 to 500): 10 and 20; bin 2: 30, 50 and 40
    np.testing.assert_allclose(curves["returns"], [15.0, 40.0])
    falls = curves["falls"]
    assert falls[199 - 1] == 0.0 and falls[200 - 1] == 0.5  # seed 0 fell at step 200: half a fall per seed
    assert falls[450 - 1] == 1.0 and falls[900 - 1] == 1.5 and falls[-1] == 1.5


def test_the_table_gives_medians_and_the_command_line_draws_the_figure(load_benchmark, tmp_path, capsys):
    bench = load_benchmark("ablations")
    folder = tmp_path / "variant"
    (folder / "runs").mkdir(parents=True)
    for seed, fell, vx in ((100, [True, True], 0.4), (101, [False, False], 0.6), (102, [True, False], 0.9)):
        run = _run(seed, [_episode(500, 1.0, fell[0]), _episode(1000, 2.0, fell[1])], vx=vx, drift=seed - 95.0)
        (folder / "runs" / f"HoneyBadger-TrackX-JTP-v0_s{seed}.json").write_text(json.dumps(run))
    out = tmp_path / "figure.png"
    assert bench.main([f"low pass={folder}", "--out", str(out), "--bin", "250"]) == 0
    assert out.stat().st_size > 0
    row = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| low pass")]
    assert row == ["| low pass | TrackX-JTP | 100, 101, 102 | 1 (0 to 2) | 0.60 | 6 deg |"]
    assert bench.main([f"low pass={folder}", "--out", str(out), "--seeds", "100", "102"]) == 0
    row = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| low pass")]
    assert row == ["| low pass | TrackX-JTP | 100, 102 | 1.5 (1 to 2) | 0.65 | 6 deg |"]
    with pytest.raises(SystemExit):
        bench.main([f"low pass={folder}", "--out", str(out), "--envs", "HoneyBadger-TrackX-CPG-v0"])
    assert "no runs in: low pass" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        bench.main([f"x={tmp_path / 'nowhere'}", "--out", str(out)])
    assert "no runs/ folder" in capsys.readouterr().err
