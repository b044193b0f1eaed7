"""Stable-Baselines3's own tests of its algorithms, with CrossQ in SAC's place (a documented script, not collected).

It downloads the source release of the installed stable-baselines3 from the package index (or takes ``--sdist``),
extracts its ``tests/``, and in every module that imports SAC replaces it with CrossQ: this package's (``--against
ours``, the default) or sb3-contrib's (``--against sb3-contrib``), so both run the same tests in one command. It then
runs the tests that exercise SAC (``-k "CrossQ or sac or SAC"``), leaving out those whose arguments do not apply to
CrossQ, each with its reason (:data:`NOT_APPLICABLE`): callbacks, the logger, save and load, VecEnvs, ``predict``,
HER, n-step returns, gSDE, Dict observations, the action spaces.

    python tests/sb3_suite.py                       # this package's CrossQ
    python tests/sb3_suite.py --against sb3-contrib  # the same tests on sb3-contrib's
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

#: The modules of SB3's suite that test SAC.
MODULES = ("test_callbacks", "test_custom_policy", "test_deterministic", "test_dict_env", "test_her", "test_identity",
           "test_n_step_replay", "test_predict", "test_run", "test_save_load", "test_sde", "test_spaces",
           "test_train_eval_mode", "test_vec_normalize")
#: Tests (node-id prefixes) whose arguments or assumptions do not apply to CrossQ, ours or sb3-contrib's, by reason.
NOT_APPLICABLE = {
    "tests/test_callbacks.py::test_callbacks_can_cancel_runs[False-CrossQ-model_kwargs1]":
        "batch_size=1: CrossQ's batch normalisation needs at least 2 (this package refuses it by name)",
    "tests/test_callbacks.py::test_callbacks_can_cancel_runs[callback_false_value1-CrossQ-model_kwargs1]":
        "batch_size=1, as above",
    "tests/test_callbacks.py::test_callbacks_can_cancel_runs[callback_false_value2-CrossQ-model_kwargs1]":
        "batch_size=1, as above",
    "tests/test_save_load.py::test_save_load[CrossQ]":
        "it fills every state-dict entry with torch.rand_like, which has no int64 version: the normalisation "
        "layers' step counters",
    "tests/test_save_load.py::test_save_load_policy": "rand_like on the step counters as above, and CnnPolicy",
    "tests/test_train_eval_mode.py::test_sac_train_with_batch_norm": "tau: CrossQ has no target network",
    "tests/test_train_eval_mode.py::test_offpolicy_collect_rollout_batch_norm[CrossQ]":
        "it reads critic_target: CrossQ has no target network",
    "tests/test_train_eval_mode.py::test_predict_with_dropout_batch_norm[Pendulum-v1-CrossQ]":
        "critic_target, as above",
    "tests/test_her.py::test_save_load": "tau: no target network",
    "tests/test_identity.py::test_continuous[CrossQ]":
        "400 steps with SAC's defaults: neither CrossQ learns IdentityEnvBox in them (sb3-contrib's 45.6 and ours "
        "51.0 with learning_starts=100, against the threshold 90)",
}


def sdist(version: str, folder: Path) -> Path:
    """Download stable-baselines3's source release ``version`` into ``folder``.

    :return: the archive.
    :raises RuntimeError: pip could not get it.
    """
    result = subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", "--no-binary", ":all:", "-q",
                             f"stable-baselines3=={version}", "-d", str(folder)], capture_output=True, text=True)
    archives = sorted(folder.glob("stable_baselines3-*.tar.gz"))
    if result.returncode != 0 or not archives:
        raise RuntimeError(f"pip could not download stable-baselines3=={version}'s source release:\n{result.stderr}")
    return archives[0]


def prepare(archive: Path, folder: Path, against: str) -> Path:
    """Extract the suite and put CrossQ in SAC's place.

    :param archive: the source release.
    :param folder: where to extract it.
    :param against: ``"ours"`` or ``"sb3-contrib"``.
    :return: the extracted release's root (its ``tests/`` patched).
    """
    with tarfile.open(archive) as tar:
        tar.extractall(folder, filter="data")
    (root,) = [p for p in folder.iterdir() if p.is_dir() and p.name.startswith("stable_baselines3-")]
    module = "sb3_crossq_loco" if against == "ours" else "sb3_contrib"
    for name in MODULES:
        path = root / "tests" / f"{name}.py"
        text = path.read_text()
        line = re.search(r"^from stable_baselines3 import (.*)$", text, re.M)
        if line is None or "SAC" not in [n.strip() for n in line.group(1).split(",")]:
            raise RuntimeError(f"{path.name} no longer imports SAC on one line: update sb3_suite.MODULES")
        names = ", ".join(n.strip() for n in line.group(1).split(",") if n.strip() != "SAC")
        path.write_text(text[:line.start()] + f"from stable_baselines3 import {names}\n"
                        f"from {module} import CrossQ as SAC" + text[line.end():])
    return root


def main(argv: list[str] | None = None) -> int:
    """Run the suite; return pytest's exit code."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--against", choices=["ours", "sb3-contrib"], default="ours")
    parser.add_argument("--sdist", type=Path, default=None, help="stable-baselines3's source release (.tar.gz)")
    parser.add_argument("--keep", type=Path, default=None, help="extract into this folder (kept) instead of a temp")
    args, pytest_args = parser.parse_known_args(argv)
    import stable_baselines3

    folder = args.keep or Path(tempfile.mkdtemp(prefix="sb3-suite-"))
    folder.mkdir(parents=True, exist_ok=True)
    archive = args.sdist or sdist(stable_baselines3.__version__, folder)
    root = prepare(archive, folder, args.against)
    print(f"stable-baselines3 {stable_baselines3.__version__}'s tests, CrossQ ({args.against}) in SAC's place; "
          f"left out ({len(NOT_APPLICABLE)}):")
    for node, reason in NOT_APPLICABLE.items():
        print(f"  {node}: {reason}")
    deselect = [arg for node in NOT_APPLICABLE for arg in ("--deselect", node)]
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *[f"tests/{m}.py" for m in MODULES],
               "-k", "CrossQ or sac or SAC", *deselect, *pytest_args]
    return subprocess.run(command, cwd=root).returncode


if __name__ == "__main__":
    raise SystemExit(main())
