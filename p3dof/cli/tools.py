"""Tool commands: ``scene`` (meshcat reference-pose gallery) and ``reference-poses``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from p3dof.cli._common import add_rig_arg, emit, rig_from_args


def cmd_scene(args: argparse.Namespace) -> int:
    from p3dof.engines import reference
    from p3dof.model.geometry import TABLE_I
    from p3dof.model.kinematics import Platform
    from p3dof.view import scene

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    g = rig_from_args(args).geometry
    refs = None if g == TABLE_I else reference.generate(g)  # the rig's own MuJoCo-assembled poses
    vis, rows = scene.reference_scene(platform=Platform(g), refs=refs)
    try:
        html = out / "reference_poses.html"
        html.write_text(scene.static_page(vis, "p3dof reference poses: p3dof closed form (links) vs MuJoCo (red C_n)"))
    finally:
        scene.close(vis)
    res: dict[str, Any] = {
        "html": str(html),
        "poses": [r.as_dict() for r in rows],
        "max_dC_m": max(r.max_dC_m for r in rows),
    }
    if args.screenshot:
        res["png"] = str(scene.screenshot(html, out / "reference_poses.png"))
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print("reference poses: p3dof closed form (links) vs MuJoCo-assembled reference (red C_n spheres)")
        for r in rows:
            print(f"  {r.name:<26} max |C_n(p3dof) - C_n(reference)| = {r.max_dC_m:.2e} m")
        print(f"  wrote {html}" + (f" and {res['png']}" if "png" in res else ""))
    return 0


def cmd_reference_poses(args: argparse.Namespace) -> int:
    from p3dof.engines import reference

    return emit(reference.dump(reference.generate()), args.out)


def cmd_bench(args: argparse.Namespace) -> int:
    from p3dof.cli._common import say
    from p3dof.outputs import check_output_dir
    from p3dof.studies.bench import run_bench, write_plots

    out = check_output_dir(args.out) if args.out else None
    report = run_bench(
        quick=args.quick,
        progress=None if args.json else (lambda m: say(f"bench: {m}")),
        view_duration=0.0 if args.no_view else None,
    )
    files = write_plots(report, out) if out is not None else []
    if out is not None:
        (out / "bench.json").write_text(json.dumps(report.as_dict(), indent=2))
        (out / "bench.md").write_text(report.markdown())
        files += [out / "bench.json", out / "bench.md"]
    if args.json:
        print(json.dumps(report.as_dict(), indent=2))
    else:
        m = report.machine
        print(f"p3dof bench ({'quick' if args.quick else 'full'}), {m['date']}, {m['cpus']} CPUs, Python {m['python']}")
        print(report.markdown())
        for f in files:
            print(f"wrote {f}")
    return 0


def add_parsers(sub: Any) -> None:
    p = sub.add_parser("bench", help="solver comparison: accuracy, limits, solve/step times, ratios to baselines")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (under a minute on 2 cores)")
    p.add_argument("--out", metavar="DIR", help="also write bench.json, bench.md and the plots here")
    p.add_argument("--json", action="store_true", help="print JSON (machine, versions, figures, ratios)")
    p.add_argument(
        "--no-view", action="store_true", help="skip the live view's latency measurement (3 wall-clock runs)"
    )
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("scene", help="meshcat scene of the reference poses vs p3dof's solution (HTML, PNG)")
    p.add_argument("--out", default="scene-out", metavar="DIR", help="output folder (default scene-out)")
    p.add_argument("--screenshot", action="store_true", help="also render a PNG with headless Chromium")
    p.add_argument("--json", action="store_true", help="print JSON")
    add_rig_arg(p)
    p.set_defaults(func=cmd_scene)

    p = sub.add_parser("reference-poses", help="regenerate the MuJoCo-assembled reference poses (Table I)")
    p.add_argument("--out", metavar="FILE", help="output YAML (default: stdout)")
    p.set_defaults(func=cmd_reference_poses)
