"""Mutation testing of the pneumatic physics and the actuator kernel.

Two parts, both run on a scratch copy of the repository (the working tree is never touched):

1. The known OCR errors of the paper (docs/physics.md "Corrections"), each applied as a source
   patch: every one must make the physics tests fail.
2. cosmic-ray over ``pneumarm/pneumatics.py`` and the kernel functions of ``pneumarm/bridge.py``
   (``pack_parameters``, ``_port_flow``, ``actuator_derivatives``, ``actuator_bias``): prints the
   mutation score and every surviving mutant (docs/physics.md lists why each survivor is
   equivalent).

The tests run with ``NUMBA_DISABLE_JIT=1`` (plain Python: no compilation per mutant) and only the
fast physics selection (``tests/test_pneumatics.py``, ``tests/test_actuator_kernel.py``).

Usage::

    pip install ".[dev]"                   # cosmic-ray
    python scripts/mutation.py             # both parts (about 20-40 min on 2 cores)
    python scripts/mutation.py --ocr-only  # part 1 only (under a minute)
    python scripts/mutation.py --json mutation.json
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TESTS = ("tests/test_pneumatics.py", "tests/test_actuator_kernel.py")
KERNEL = ("pack_parameters", "_port_flow", "actuator_derivatives", "actuator_bias")
EXHAUST_CALL = "mdot = -_port_flow(gain, bias, GAIN_EXH_A, p1, t1, bias[BIAS_P4], ts, gamma)"
# Cd2 as printed (ratio p1/p4) or with the supply (p1/ps1), applied to the exhaust only by
# rescaling the correct flow with Cd_wrong / Cd_right.
CD2_RIGHT = "(gain[GAIN_EXH_B] - gain[GAIN_EXH_C] * bias[BIAS_P4] / p1)"


@dataclass(frozen=True)
class Patch:
    """One known error of the OCR'd text, as a textual change of one source file."""

    name: str
    path: str
    old: str
    new: str


OCR_ERRORS = (
    Patch("Cd without the Cb term", "pneumarm/pneumatics.py",
          "cd = discharge_a - discharge_b * ratio", "cd = discharge_a"),
    Patch("Cd2 = Ca2 - Cb2 p1/p4 (as printed)", "pneumarm/bridge.py", EXHAUST_CALL,
          EXHAUST_CALL + " * (gain[GAIN_EXH_B] - gain[GAIN_EXH_C] * p1 / bias[BIAS_P4]) / " + CD2_RIGHT),
    Patch("Cd2 = Ca2 - Cb2 p1/ps1", "pneumarm/bridge.py", EXHAUST_CALL,
          EXHAUST_CALL + " * (gain[GAIN_EXH_B] - gain[GAIN_EXH_C] * p1 / gain[GAIN_PS1]) / " + CD2_RIGHT),
    Patch("Ts instead of T1 upstream on the exhaust", "pneumarm/bridge.py", EXHAUST_CALL,
          EXHAUST_CALL.replace("p1, t1, bias[BIAS_P4]", "p1, ts, bias[BIAS_P4]")),
    Patch("g inside K", "pneumarm/pneumatics.py", "return math.sqrt(gamma / gas_constant",
          "return math.sqrt(9.80665 * gamma / gas_constant"),
    Patch("N(r) without 1/k_n", "pneumarm/pneumatics.py", "return math.sqrt(max(s, 0.0)) / normaliser",
          "return math.sqrt(max(s, 0.0))"),
    Patch("N(r) times k_n (as printed)", "pneumarm/pneumatics.py", "return math.sqrt(max(s, 0.0)) / normaliser",
          "return math.sqrt(max(s, 0.0)) * normaliser"),
    Patch("exhaust not choking", "pneumarm/bridge.py",
          "gamma, bias[BIAS_RC], bias[BIAS_KN], bias[BIAS_K])",
          "gamma, bias[BIAS_RC] if first == GAIN_FILL_A else 0.0, bias[BIAS_KN], bias[BIAS_K])"),
    Patch("fill with 1/sqrt(T10) instead of 1/sqrt(Ts)", "pneumarm/bridge.py",
          "mdot = _port_flow(gain, bias, GAIN_FILL_A, gain[GAIN_PS1], ts, p1, t1, gamma)",
          "mdot = _port_flow(gain, bias, GAIN_FILL_A, gain[GAIN_PS1], dyn[DYN_T_REF], p1, t1, gamma)"),
    Patch("fill times sqrt(T10) (as printed)", "pneumarm/bridge.py",
          "mdot = _port_flow(gain, bias, GAIN_FILL_A, gain[GAIN_PS1], ts, p1, t1, gamma)",
          "mdot = _port_flow(gain, bias, GAIN_FILL_A, gain[GAIN_PS1], ts, p1, t1, gamma)"
          " * math.sqrt(ts) * math.sqrt(dyn[DYN_T_REF])"),
)


def scratch_copy() -> Path:
    """A copy of the package, controllers, models and tests that imports itself, not the install."""
    target = Path(tempfile.mkdtemp(prefix="pneumarm-mutation-"))
    for name in ("pneumarm", "controllers", "models", "tests"):
        shutil.copytree(ROOT / name, target / name, ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    shutil.copy(ROOT / "pyproject.toml", target)
    return target


def environment() -> dict[str, str]:
    return {**os.environ, "NUMBA_DISABLE_JIT": "1", "PYTHONDONTWRITEBYTECODE": "1"}


def test_command() -> list[str]:
    return [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *TESTS]


def run_tests(folder: Path) -> bool:
    """True if the physics selection passes in ``folder``."""
    done = subprocess.run(test_command(), cwd=folder, env=environment(), capture_output=True, text=True)
    return done.returncode == 0


def ocr_errors(folder: Path) -> list[dict[str, object]]:
    """Apply each OCR error alone; a surviving one (tests still pass) is a missing test."""
    if not run_tests(folder):
        raise SystemExit("the physics tests fail without any mutation")
    results = []
    for patch in OCR_ERRORS:
        path = folder / patch.path
        original = path.read_text()
        if original.count(patch.old) != 1:
            raise SystemExit(f"{patch.name}: {patch.old!r} must occur exactly once in {patch.path}")
        path.write_text(original.replace(patch.old, patch.new))
        try:
            killed = not run_tests(folder)
        finally:
            path.write_text(original)
        results.append({"mutant": patch.name, "killed": killed})
        print(f"  {'killed  ' if killed else 'SURVIVED'}  {patch.name}", flush=True)
    return results


def cosmic_ray(folder: Path) -> dict[str, object]:
    """cosmic-ray over the physics module and the kernel functions of the bridge."""
    config = folder / "cosmic-ray.toml"
    command = " ".join(test_command())
    config.write_text(
        "[cosmic-ray]\n"
        'module-path = ["pneumarm/pneumatics.py", "pneumarm/bridge.py"]\n'
        "timeout = 60.0\n"
        "excluded-modules = []\n"
        f"test-command = {json.dumps(command)}\n"
        '[cosmic-ray.distributor]\nname = "local"\n')
    session = folder / "session.sqlite"
    env = environment()
    subprocess.run(["cosmic-ray", "init", str(config), str(session)], cwd=folder, env=env, check=True)
    _skip_outside_kernel(session)
    subprocess.run(["cosmic-ray", "exec", str(config), str(session)], cwd=folder, env=env, check=True)
    dump = subprocess.run(["cosmic-ray", "dump", str(session)], cwd=folder, env=env, check=True,
                          capture_output=True, text=True).stdout
    killed, survivors, total = 0, [], 0
    for line in dump.splitlines():
        item, result = json.loads(line)
        if result is None or result["worker_outcome"] == "skipped":
            continue
        total += 1
        if result["test_outcome"] != "survived":  # killed, or incompetent (the tests could not run)
            killed += 1
            continue
        mutation = item["mutations"][0]
        survivors.append({"module": mutation["module_path"], "function": mutation["definition_name"],
                          "line": mutation["start_pos"][0], "operator": mutation["operator_name"],
                          "occurrence": mutation["occurrence"], "diff": result.get("diff", "")})
    score = killed / total if total else float("nan")
    print(f"cosmic-ray: {killed} of {total} mutants killed (score {score:.3f}); {len(survivors)} survived")
    for s in survivors:
        print(f"  {s['module']}:{s['line']} {s['function']} {s['operator']}")
        print("    " + "\n    ".join(line for line in str(s["diff"]).splitlines()
                                    if line.startswith(("+", "-")) and not line.startswith(("+++", "---"))))
    return {"killed": killed, "total": total, "score": score, "survivors": survivors}


def _skip_outside_kernel(session: Path) -> None:
    """Mark the bridge's mutants outside the kernel functions (ctypes plumbing, dispatcher) skipped."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    with use_db(str(session), WorkDB.Mode.open) as db:
        skip = [item.job_id for item in db.work_items
                if any(m.module_path.name == "bridge.py" and (m.definition_name or "").split(".")[-1] not in KERNEL
                       for m in item.mutations)]
        db.set_multiple_results(skip, WorkResult(worker_outcome=WorkerOutcome.SKIPPED,
                                                 output="outside the actuator kernel"))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ocr-only", action="store_true", help="only apply the known OCR errors")
    parser.add_argument("--json", help="also write the results to this JSON file")
    parser.add_argument("--keep", action="store_true", help="keep the scratch copy")
    args = parser.parse_args()
    folder = scratch_copy()
    try:
        print("known OCR errors (each must make the physics tests fail):")
        report: dict[str, object] = {"ocr_errors": ocr_errors(folder)}
        if not args.ocr_only:
            report["cosmic_ray"] = cosmic_ray(folder)
    finally:
        if args.keep:
            print(f"scratch copy kept in {folder}")
        else:
            shutil.rmtree(folder, ignore_errors=True)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    ocr = report["ocr_errors"]
    assert isinstance(ocr, list)
    return 0 if all(r["killed"] for r in ocr) else 1


if __name__ == "__main__":
    sys.exit(main())
