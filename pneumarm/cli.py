"""Command line: ``pneumarm {demo,run,list,reproduce,view,replay}``."""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path
from typing import Any

from pneumarm.errors import ControllerError, ParameterError, SimulationError

__all__ = ["main", "parse_assignments"]

CONTROLLER_OPTIONS = ("friction_feedforward", "model_feedforward", "inertia_feedforward", "bias_feedforward",
                      "velocity_lead", "dead_band")
"""Keyword options of the shipped controllers settable with ``--set controller.<option>=VALUE``."""


def _number_or_text(text: str) -> Any:
    try:
        return float(text)
    except ValueError:
        return {"true": True, "false": False}.get(text.lower(), text)


def parse_assignments(assignments: list[str], model: Any
                      ) -> tuple[Any, dict[str, Any], dict[str, Any], dict[str, Any]]:
    """Apply ``--set`` assignments; return (model, run settings, cascade settings, controller options).

    Accepted forms (SI values):
        ``<joint>.<actuator parameter>=VALUE``      e.g. ``extend.supply_pressure=4e5``
        ``controller.<joint>.<setting>=VALUE``      e.g. ``controller.extend.natural_frequency=10``
        ``controller.<option>=VALUE``               e.g. ``controller.bias_feedforward=false``
        ``sensors.<setting>=VALUE``                 e.g. ``sensors.position_noise=1e-5``
        ``control_period|timestep|integrator|settle_time=VALUE``
    """
    from pneumarm.parameters import ActuatorParameters, CascadeSettings
    from pneumarm.run import RunSettings
    from pneumarm.sensors import SensorSettings

    actuator_fields = {f.name for f in dataclasses.fields(ActuatorParameters)} - {"joint", "valve"}
    cascade_fields = {f.name for f in dataclasses.fields(CascadeSettings)}
    run_fields = {f.name for f in dataclasses.fields(RunSettings)} - {"sensors", "native"}
    sensor_fields = {f.name for f in dataclasses.fields(SensorSettings)}
    run: dict[str, Any] = {}
    sensors: dict[str, Any] = {}
    cascades = dict(model.cascades)
    changes: dict[str, dict[str, Any]] = {}
    options: dict[str, Any] = {}
    for item in assignments:
        key, sep, text = item.partition("=")
        if not sep:
            raise ParameterError(f"--set {item!r}: must be PARAM=VALUE")
        value = _number_or_text(text)
        parts = key.split(".")
        if len(parts) == 1 and key in run_fields:
            run[key] = value
        elif len(parts) == 2 and parts[0] == "sensors" and parts[1] in sensor_fields:
            sensors[parts[1]] = int(value) if parts[1] == "seed" else value
        elif len(parts) == 2 and parts[0] == "controller" and parts[1] in CONTROLLER_OPTIONS:
            options[parts[1]] = value
        elif len(parts) == 3 and parts[0] == "controller" and parts[1] in cascades and parts[2] in cascade_fields:
            cascades[parts[1]] = dataclasses.replace(cascades[parts[1]], **{parts[2]: value})
        elif len(parts) == 2 and parts[0] in model.parameters and parts[1] in actuator_fields:
            changes.setdefault(parts[0], {})[parts[1]] = value
        else:
            raise ParameterError(
                f"--set {key!r}: must be one of {sorted(run_fields)}, sensors.<{'|'.join(sorted(sensor_fields))}>, "
                f"controller.<joint>.<{'|'.join(sorted(cascade_fields))}>, "
                f"controller.<{'|'.join(CONTROLLER_OPTIONS)}>, or <joint>.<actuator parameter> "
                f"with joint in {list(model.joints)}")
    if changes:
        model = model.with_parameters(**{j: dataclasses.replace(model.parameters[j], **c)
                                         for j, c in changes.items()})
    if sensors:
        run["sensors"] = SensorSettings(**sensors)
    return model, run, cascades, options


def _accuracy_table(summary: dict[str, Any]) -> str:
    rows = [f"{'step':>4} {'joint':<11} {'target':>10} {'reached':>10} {'error':>9} {'unit':<4} "
            f"{'settle':>8} {'overshoot':>9}"]
    for move in summary["moves"]:
        for joint, r in move["joints"].items():
            scale, unit = (1e3, "mm") if r["unit"] == "m" else (180 / math.pi, "deg")
            settle = r["settle_after_move_s"]
            rows.append(f"{move['step']:>4} {joint:<11} {r['target'] * scale:10.3f} {r['reached'] * scale:10.3f} "
                        f"{r['error'] * scale:9.3f} {unit:<4} "
                        f"{'-' if settle is None else f'{max(settle, 0.0):.2f} s':>8} "
                        f"{r['overshoot_pct'] or 0.0:8.2f}%")
    return "\n".join(rows)


def _worst_errors(summary: dict[str, Any]) -> str:
    worst: dict[str, float] = {}
    units: dict[str, str] = {}
    for move in summary["moves"]:
        for joint, r in move["joints"].items():
            worst[joint] = max(worst.get(joint, 0.0), abs(r["error"]))
            units[joint] = r["unit"]
    parts = [f"{j} {e * 1e3:.3f} mm" if units[j] == "m" else f"{j} {math.degrees(e):.3f} deg"
             for j, e in worst.items()]
    return "worst |error| per joint: " + ", ".join(parts)


def _run(args: argparse.Namespace, motion: str) -> int:
    from controllers import make_controller
    from pneumarm.models import load_model
    from pneumarm.run import RunSettings, find_motion, prepare_motion, read_motion_model, run_motion, write_summary
    from pneumarm.runfolder import RunFolder

    path = find_motion(motion)
    out = Path(args.out)
    RunFolder.check(out, overwrite=args.overwrite)  # at once: loading the model takes a while
    model = load_model(read_motion_model(path))
    model, run_changes, cascades, options = parse_assignments(args.set or [], model)
    if args.controller == "pwm_cascade":
        options["settings"] = cascades
    controller = make_controller(args.controller, **options)
    if args.record_period is not None:
        run_changes["record_period"] = args.record_period
    settings = RunSettings(**run_changes)
    prepare_motion(path, model, settings)  # refuse a bad motion before the output folder is made
    for option in ("still", "video"):
        name = getattr(args, option, None)
        if name is not None and Path(name).name != name:
            raise ParameterError(f"--{option} {name!r}: must be a file name (it is written into the --out folder)")
    with RunFolder.open(out, overwrite=args.overwrite) as folder:
        observer = None
        viewer = None
        if getattr(args, "view", False):
            from pneumarm.viewer import open_live_viewer

            viewer = open_live_viewer(model.name, speed=args.speed, open_browser=args.open_browser)
            print(f"meshcat viewer: {viewer.url}")
            observer = viewer.observe
        print(f"running {path.stem} on {model.name} with {controller.name} -> {out}", flush=True)
        failure = None
        try:
            try:
                result = run_motion(path, folder, controller=controller, model=model, settings=settings,
                                    observer=observer, csv=args.csv)
            except SimulationError as error:
                if not hasattr(error, "result"):  # no partial results to show
                    raise
                result, failure = error.result, error
            if viewer is not None and getattr(args, "keep_open", False) and result.recording.status == "ok":
                print(f"motion done; the viewer stays at {viewer.url} until Ctrl-C")
                _wait_for_interrupt()
        finally:
            if viewer is not None:
                viewer.close()
        s = result.summary
        if getattr(args, "still", None) or getattr(args, "video", None):
            from pneumarm.render import render_still, render_video

            rec = result.recording
            if args.still and rec.size:
                folder.write_with(args.still, lambda p: render_still(model.model, rec.qpos[-1], p))
            if args.video and rec.size:
                folder.write_with(args.video, lambda p: render_video(model.model, rec.times, rec.qpos, p))
            write_summary(folder, s)
    print(_accuracy_table(s))
    print(_worst_errors(s))
    flag = {"ok": "", "interrupted": "  [INTERRUPTED: partial results]",
            "diverged": "  [DIVERGED: partial results]"}[s["status"]]
    print(f"air consumed {s['air_consumed_total_kg'] * 1e3:.2f} g, valve switches "
          f"{sum(s['valve_switches'].values())}, simulated {s['simulated_time_s']:.2f} s in "
          f"{s['wall_time_s']:.2f} s ({s['real_time_factor'] or 0.0:.1f}x real time)" + flag)
    print(f"results in {out}/")
    if failure is not None:
        print(f"pneumarm: diverged: {failure}", file=sys.stderr)
        return 3
    return 130 if s["status"] == "interrupted" else 0


def _wait_for_interrupt() -> None:
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass


def _list(_: argparse.Namespace) -> int:
    from controllers import CONTROLLERS
    from pneumarm.models import available_models
    from pneumarm.run import available_motions

    print("models:      " + ", ".join(available_models()))
    print("motions:")
    for name, path in available_motions().items():
        print(f"  {name:<20} ({path.parent.parent.name})")
    print("controllers: " + ", ".join(sorted(CONTROLLERS)))
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from pneumarm.reproduce import reproduce

    reproduce(args.out)
    return 0


def _replay(args: argparse.Namespace) -> int:
    from pneumarm.viewer import export_html, replay

    if args.html:
        export_html(args.run_dir, args.html)
        print(f"wrote {args.html}")
        return 0
    replay(args.run_dir, open_browser=args.open_browser, wait=True)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pneumarm", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    def run_options(p: argparse.ArgumentParser, out: str) -> None:
        p.add_argument("--out", default=out, help="output folder (default: %(default)s)")
        p.add_argument("--controller", default="pwm_cascade", help="controller name (pneumarm list)")
        p.add_argument("--set", action="append", metavar="PARAM=VALUE",
                       help="override a parameter (SI units), e.g. extend.supply_pressure=4e5")
        p.add_argument("--video", metavar="FILE.mp4", help="also render an MP4 into the output folder")
        p.add_argument("--still", metavar="FILE.png", help="also render a still of the final pose")
        p.add_argument("--overwrite", action="store_true",
                       help="replace an earlier run in the output folder (its files only)")
        p.add_argument("--csv", action="store_true", help="also write timeseries.csv (large for long runs)")
        p.add_argument("--record-period", type=float, metavar="SECONDS",
                       help="time between recorded samples, a multiple of the control period (default: every "
                            "control period)")

    demo = sub.add_parser("demo", help="run the default pick-and-place headless and print its accuracy")
    run_options(demo, "runs/demo")
    demo.set_defaults(func=lambda a: _run(a, "pick_and_place"))
    run = sub.add_parser("run", help="run a scripted motion headless")
    run.add_argument("motion", help="motion file or shipped motion name (pneumarm list)")
    run_options(run, "runs/latest")
    run.add_argument("--view", action="store_true", help="also show it live in meshcat")
    run.add_argument("--speed", type=float, default=1.0, help="live view speed factor")
    run.add_argument("--open-browser", action="store_true")
    run.set_defaults(func=lambda a: _run(a, a.motion))
    view = sub.add_parser("view", help="simulate a motion and watch it live in meshcat")
    view.add_argument("motion")
    run_options(view, "runs/view")
    view.add_argument("--speed", type=float, default=1.0, help="speed factor against the wall clock")
    view.add_argument("--open-browser", action="store_true")
    view.add_argument("--close", dest="keep_open", action="store_false",
                      help="close the viewer when the motion ends (default: keep it until Ctrl-C)")
    view.set_defaults(func=lambda a: _run(argparse.Namespace(**{**vars(a), "view": True}), a.motion))
    sub.add_parser("list", help="list models, motions and controllers").set_defaults(func=_list)
    rep = sub.add_parser("reproduce", help="reproduce the paper's Figs 4, 6, 7, 8 (single axis)")
    rep.add_argument("--out", default="runs/reproduce")
    rep.set_defaults(func=_reproduce)
    replay_p = sub.add_parser("replay", help="replay a recorded run in meshcat")
    replay_p.add_argument("run_dir")
    replay_p.add_argument("--html", help="write a self-contained HTML animation instead")
    replay_p.add_argument("--open-browser", action="store_true")
    replay_p.set_defaults(func=_replay)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pneumarm`` command."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ParameterError as error:
        print(f"pneumarm: error: {error}", file=sys.stderr)
        return 2
    except (SimulationError, ControllerError) as error:
        print(f"pneumarm: run failed: {error}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("pneumarm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
