"""Mutation testing of the pneumatic physics and the actuator kernel.

Two parts, both run on a scratch copy of the repository (the working tree is never touched):

1. The known OCR errors of the paper (docs/physics.md "Corrections"), each applied as a source
   patch: every one must make the physics tests fail.
2. cosmic-ray over ``pneumarm/physics/pneumatics.py``, the kernel functions of ``pneumarm/actuator/bridge.py``
   (``pack_parameters``, ``_derivatives``, ``_chamber_rates``, ``actuator_bias``) and the shipped valve models' flow
   laws in ``pneumarm/actuator/parameters.py``: prints the mutation score and every surviving mutant
   (docs/physics.md lists why each survivor is equivalent).

The tests run with ``NUMBA_DISABLE_JIT=1`` (plain Python: no compilation per mutant) and only the
fast physics selection (``tests/physics/test_pneumatics.py``, ``tests/actuator/test_actuator_kernel.py``).

Usage::

    pip install ".[dev]"                   # cosmic-ray
    python scripts/mutation.py             # both parts (1501 mutants: about 1 s of CPU each)
    python scripts/mutation.py --ocr-only  # part 1 only (under a minute)
    python scripts/mutation.py --shard 0/3 --json m0.json   # ... 1/3, 2/3 side by side, then
    python scripts/mutation.py --combine m0.json m1.json m2.json
    python scripts/mutation.py --recheck m0.json m1.json m2.json  # survivors against newer tests
"""

from __future__ import annotations

import argparse
import difflib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
# The broadest first: -x stops early.
TESTS = ("tests/actuator/test_actuator_kernel.py", "tests/physics/test_pneumatics.py")
KERNEL = ("pack_parameters", "_derivatives", "_chamber_rates", "actuator_bias", "_on_off_orifice_flows",
          "_on_off_iso6358_flows")
FLOW_LAWS = "pneumarm/actuator/parameters.py"  # the shipped valve models (pneumarm.actuator.valves protocol)
EXHAUST_CALL = "exhaust = phys.orifice_mass_flow_of(p1, t1, p4, t4, valve[3], valve[4], valve[5], gamma, rc, kn, k)"
# Cd2 as printed (ratio p1/p4) or with the supply (p1/ps1), applied to the exhaust only by
# rescaling the correct flow with Cd_wrong / Cd_right.
CD2_RIGHT = "(valve[4] - valve[5] * p4 / p1)"
KERNEL_FLOW_CALL = "supply_pressure, ts, p1, t1, bias[BIAS_P4], ts,"
NET_FLOW = "mdot = fill - exhaust"


@dataclass(frozen=True)
class Patch:
    """One known error of the OCR'd text, as a textual change of one source file."""

    name: str
    path: str
    old: str
    new: str


OCR_ERRORS = (
    Patch("Cd without the Cb term", "pneumarm/physics/pneumatics.py",
          "cd = discharge_a - discharge_b * ratio", "cd = discharge_a"),
    Patch("Cd2 = Ca2 - Cb2 p1/p4 (as printed)", FLOW_LAWS, EXHAUST_CALL,
          EXHAUST_CALL + " * (valve[4] - valve[5] * p1 / p4) / " + CD2_RIGHT),
    Patch("Cd2 = Ca2 - Cb2 p1/ps1", FLOW_LAWS, EXHAUST_CALL,
          EXHAUST_CALL + " * (valve[4] - valve[5] * p1 / supply_pressure) / " + CD2_RIGHT),
    Patch("Ts instead of T1 upstream on the exhaust", FLOW_LAWS, EXHAUST_CALL,
          EXHAUST_CALL.replace("p1, t1, p4", "p1, t4, p4")),
    Patch("g inside K", "pneumarm/physics/pneumatics.py", "return math.sqrt(gamma / gas_constant",
          "return math.sqrt(9.80665 * gamma / gas_constant"),
    Patch("N(r) without 1/k_n", "pneumarm/physics/pneumatics.py", "return math.sqrt(max(s, 0.0)) / normaliser",
          "return math.sqrt(max(s, 0.0))"),
    Patch("N(r) times k_n (as printed)", "pneumarm/physics/pneumatics.py", "return math.sqrt(max(s, 0.0)) / normaliser",
          "return math.sqrt(max(s, 0.0)) * normaliser"),
    Patch("exhaust not choking", FLOW_LAWS, EXHAUST_CALL,
          EXHAUST_CALL.replace("gamma, rc, kn, k)", "gamma, 0.0, kn, k)")),
    Patch("fill with 1/sqrt(T10) instead of 1/sqrt(Ts)", "pneumarm/actuator/bridge.py", KERNEL_FLOW_CALL,
          KERNEL_FLOW_CALL.replace("supply_pressure, ts,", "supply_pressure, dyn[DYN_T_REF],")),
    Patch("fill times sqrt(T10) (as printed)", "pneumarm/actuator/bridge.py", NET_FLOW,
          "mdot = fill * math.sqrt(ts) * math.sqrt(dyn[DYN_T_REF]) - exhaust"),
)


def scratch_copy() -> Path:
    """A copy of the package, controllers, models and tests that imports itself, not the install."""
    target = Path(tempfile.mkdtemp(prefix="pneumarm-mutation-"))
    for name in ("pneumarm", "controllers", "models", "tests"):
        shutil.copytree(ROOT / name, target / name, ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    shutil.copy(ROOT / "pyproject.toml", target)
    return target


def environment() -> dict[str, str]:
    # No JIT (plain Python, nothing to compile per mutant); no third-party pytest plugins (ray,
    # hypothesis, playwright) that would otherwise load for every mutant.
    return {**os.environ, "NUMBA_DISABLE_JIT": "1", "PYTHONDONTWRITEBYTECODE": "1",
            "PYTEST_DISABLE_PLUGIN_AUTOLOAD": "1"}


def test_command() -> list[str]:
    return [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *TESTS]


def run_tests(folder: Path) -> bool:
    """True if the physics selection passes in ``folder``."""
    # The copy's shipped controllers (controllers/pneumarm_controllers) shadow the installed ones.
    env = {**environment(), "PYTHONPATH": os.pathsep.join([str(folder), str(folder / "controllers")])}
    done = subprocess.run(test_command(), cwd=folder, env=env, capture_output=True, text=True)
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


def cosmic_ray(folder: Path, limit: int | None = None, shard: tuple[int, int] = (0, 1)) -> dict[str, object]:
    """cosmic-ray's mutants of the physics module and the bridge's kernel functions.

    cosmic-ray enumerates the mutants (``cosmic-ray init``) and makes each mutated source; they are
    tested here by forking a process that has already imported the heavy libraries (numpy,
    numba, mujoco, pytest) and runs the physics selection in-process on the mutated file: about
    5x faster than ``cosmic-ray exec``, which starts a new interpreter per mutant.
    """
    from cosmic_ray.mutating import mutate_code
    from cosmic_ray.plugins import get_operator
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome, WorkResult

    config = folder / "cosmic-ray.toml"
    config.write_text(
        "[cosmic-ray]\n"
        f'module-path = ["pneumarm/physics/pneumatics.py", "pneumarm/actuator/bridge.py", "{FLOW_LAWS}"]\n'
        "timeout = 60.0\n"
        "excluded-modules = []\n"
        f"test-command = {json.dumps(' '.join(test_command()))}\n"
        '[cosmic-ray.distributor]\nname = "local"\n')
    session = folder / "session.sqlite"
    subprocess.run(["cosmic-ray", "init", str(config), str(session)], cwd=folder, env=environment(), check=True,
                   capture_output=True)
    survivors: list[dict[str, object]] = []
    killed = total = 0
    os.chdir(folder)
    sys.path.insert(0, str(folder))
    with use_db(str(session), WorkDB.Mode.open) as db:
        items = [item for item in db.work_items if _in_scope(item.mutations[0])]
        # Job ids are random per init: order by the mutation itself so that shards partition it.
        items.sort(key=lambda i: (str(i.mutations[0].module_path), i.mutations[0].operator_name,
                                  i.mutations[0].occurrence))
        items = items[shard[0]::shard[1]]
        if limit is not None:
            items = items[:limit]
        for number, item in enumerate(items, start=1):
            spec = item.mutations[0]
            path = folder / spec.module_path
            original = path.read_text()
            mutated = mutate_code(original, get_operator(spec.operator_name)(**spec.operator_args), spec.occurrence)
            if mutated is None:
                continue
            path.write_text(mutated)
            try:
                outcome = _run_forked()
            finally:
                path.write_text(original)
            diff = "\n".join(difflib.unified_diff(original.splitlines(), mutated.splitlines(), lineterm="", n=0))
            db.set_result(item.job_id, WorkResult(worker_outcome=WorkerOutcome.NORMAL, output="",
                                                  test_outcome=TestOutcome.SURVIVED if outcome else TestOutcome.KILLED,
                                                  diff=diff))
            total += 1
            if outcome:
                survivors.append({"module": str(spec.module_path), "function": spec.definition_name,
                                  "line": spec.start_pos[0], "operator": spec.operator_name,
                                  "occurrence": spec.occurrence, "diff": diff})
            else:
                killed += 1
            if number % 50 == 0:
                print(f"  {number}/{len(items)} mutants, {len(survivors)} survived", flush=True)
    score = killed / total if total else float("nan")
    print(f"cosmic-ray mutants: {killed} of {total} killed (score {score:.3f}); {len(survivors)} survived")
    for s in survivors:
        print(f"  {s['module']}:{s['line']} {s['function']} {s['operator']}")
        print("    " + "\n    ".join(line for line in str(s["diff"]).splitlines()
                                    if line.startswith(("+", "-")) and not line.startswith(("+++", "---"))))
    return {"killed": killed, "total": total, "score": score, "survivors": survivors}


def _in_scope(spec: Any) -> bool:
    """The physics module, the bridge's kernel functions (not its ctypes plumbing or dispatcher), the flow laws."""
    if Path(str(spec.module_path)).name == "pneumatics.py":
        return True
    return (spec.definition_name or "").split(".")[-1] in KERNEL


def _run_forked(timeout: float = 60.0) -> bool:
    """Run the physics selection in a forked child on the files as they are now; True if it passes."""
    import pytest

    pid = os.fork()
    if pid == 0:  # child: fresh imports of pneumarm (never imported by the parent), quiet output
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        code = 1
        try:
            code = int(pytest.main(["-x", "-q", "-p", "no:cacheprovider", *TESTS]))
        finally:
            os._exit(code)
    deadline = time.monotonic() + timeout
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status) == 0
        if time.monotonic() > deadline:  # an endless loop: the tests did not pass
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return False
        time.sleep(0.01)


def _preload() -> None:
    """Import the heavy libraries once in the parent (never pneumarm: the children import it fresh)."""
    os.environ.update(environment())
    import mujoco  # noqa: F401
    import numba  # noqa: F401
    import numpy  # noqa: F401
    import pytest  # noqa: F401


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ocr-only", action="store_true", help="only apply the known OCR errors")
    parser.add_argument("--json", help="also write the results to this JSON file")
    parser.add_argument("--keep", action="store_true", help="keep the scratch copy")
    parser.add_argument("--limit", type=int, help="test only the first LIMIT cosmic-ray mutants")
    parser.add_argument("--shard", default="0/1", metavar="K/N",
                        help="test every N-th cosmic-ray mutant from the K-th (run N of these side by side)")
    parser.add_argument("--combine", nargs="+", metavar="JSON", help="add up the --json files of N shards")
    parser.add_argument("--recheck", nargs="+", metavar="JSON",
                        help="test the survivors listed in these --json files against the current tests")
    args = parser.parse_args()
    if args.combine:
        return _combine(args.combine)
    k, _, n = args.shard.partition("/")
    folder = scratch_copy()
    if args.recheck:
        _preload()
        try:
            still = recheck(folder, args.recheck)
        finally:
            shutil.rmtree(folder, ignore_errors=True)
        if args.json:
            Path(args.json).write_text(json.dumps({"survivors": still}, indent=2) + "\n")
        return 0
    try:
        print("known OCR errors (each must make the physics tests fail):")
        report: dict[str, object] = {"ocr_errors": ocr_errors(folder)}
        if not args.ocr_only:
            _preload()
            report["cosmic_ray"] = cosmic_ray(folder, args.limit, (int(k), int(n)))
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


def recheck(folder: Path, paths: list[str]) -> list[dict[str, object]]:
    """Test the survivors of earlier runs (their --json files) against the current tests.

    The mutants are rebuilt from (operator, occurrence) on the current sources, so the physics
    module and the bridge must not have changed since those runs.
    """
    from cosmic_ray.mutating import mutate_code
    from cosmic_ray.plugins import get_operator

    os.chdir(folder)
    sys.path.insert(0, str(folder))
    reports = [json.loads(Path(p).read_text()) for p in paths]  # a run's --json or a recheck's
    survivors = [s for r in reports for s in r.get("cosmic_ray", r)["survivors"]]
    still = []
    for s in survivors:
        path = folder / str(s["module"])
        original = path.read_text()
        mutated = mutate_code(original, get_operator(str(s["operator"]))(), int(str(s["occurrence"])))
        if mutated is None or "\n".join(difflib.unified_diff(original.splitlines(), mutated.splitlines(), lineterm="",
                                                             n=0)) != s["diff"]:
            raise SystemExit(f"{s['module']}:{s['line']} {s['operator']}: the source changed since the run")
        path.write_text(mutated)
        try:
            survived = _run_forked()
        finally:
            path.write_text(original)
        print(f"  {'SURVIVES' if survived else 'killed  '}  {s['module']}:{s['line']} {s['function']} {s['operator']}")
        if survived:
            still.append(s)
    print(f"{len(survivors) - len(still)} of {len(survivors)} earlier survivors killed by the current tests")
    return still


def _combine(paths: list[str]) -> int:
    parts = [json.loads(Path(p).read_text())["cosmic_ray"] for p in paths]
    killed, total = sum(p["killed"] for p in parts), sum(p["total"] for p in parts)
    survivors = [s for p in parts for s in p["survivors"]]
    print(f"cosmic-ray mutants: {killed} of {total} killed (score {killed / total:.3f}); {len(survivors)} survived")
    for s in sorted(survivors, key=lambda s: (s["module"], s["line"])):
        changed = [line for line in s["diff"].splitlines() if line.startswith(("+", "-"))
                   and not line.startswith(("+++", "---"))]
        print(f"  {s['module']}:{s['line']} {s['function']} {s['operator']}: "
              + " => ".join(c.strip() for c in changed))
    return 0


if __name__ == "__main__":
    sys.exit(main())
