"""How many poses give what accuracy (the table of docs/calibration.md), and the sign-convention
figure docs/img/calibration_signs.png. Run: python benchmarks/calibration_study.py [--seeds N]"""

import argparse
import math
import time
from pathlib import Path

import numpy as np

from p3dof.calibration.study import accuracy
from p3dof.model.rig import Rig

ROOT = Path(__file__).resolve().parent.parent

SCENARIOS = [
    # (label, fit, heave, sigma_mm, length_mm, azimuth_deg, poses)
    ("level", "offsets", False, 0.5, 0.0, 0.0, (3, 6, 12, 24)),
    ("level + tape (0.5 mm)", "offsets", True, 0.5, 0.0, 0.0, (3, 6, 12, 24)),
    ("level + gauge (0.05 mm)", "offsets", True, 0.05, 0.0, 0.0, (3, 6, 12, 24)),
    ("level + tape, build errors not fitted", "offsets", True, 0.5, 0.5, 0.2, (12, 24)),
    ("level + gauge, build errors not fitted", "offsets", True, 0.05, 0.5, 0.2, (12, 24)),
    ("level, build errors not fitted", "offsets", False, 0.5, 0.5, 0.2, (12,)),
    ("level + gauge, --fit geometry", "geometry", True, 0.05, 0.5, 0.2, (24, 48)),
    ("level, --fit geometry", "geometry", False, 0.05, 0.5, 0.2, (48,)),
]


def table(seeds: int) -> str:
    rig = Rig()
    rows = [
        "| readings | build errors (±mm, ±deg) | fit | poses | crank error RMS [deg] | differential [deg] "
        "| worst [deg] | reported std [deg] | common offset fitted | tilt error before → after [deg] "
        "| heave error before → after [mm] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, fit, heave, smm, lmm, az, counts in SCENARIOS:
        for n in counts:
            t0 = time.perf_counter()
            a = accuracy(
                rig,
                n,
                fit=fit,
                heave=heave,
                sigma_mm=smm,
                length_mm=lmm,
                azimuth_deg=az,
                seeds=seeds if fit == "offsets" else max(3, seeds // 4),
            )
            build = f"{lmm:g}, {az:g}" if lmm or az else "none"
            rows.append(
                f"| {label} | {build} | {fit} | {n} | {a.rms:.3f} | {a.rms_differential:.3f} | {a.worst:.3f} "
                f"| {a.std:.3f} | {a.common_seen:.0%} | {a.tilt_before:.3f} → {a.tilt_after:.3f} "
                f"| {a.heave_before:.2f} → {a.heave_after:.2f} |"
            )
            print(rows[-1], f"({time.perf_counter() - t0:.1f} s)", flush=True)
    return "\n".join(rows)


def figure(path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, side, front) = plt.subplots(1, 3, figsize=(13, 4.4))
    # top view: world axes, motors, the two tilt axes
    az = np.radians([0, 120, 240])
    R = 281.33
    top.plot(R * np.cos(az), R * np.sin(az), "s", color="tab:blue", ms=10)
    for n, a in enumerate(az, start=1):
        top.annotate(f"motor {n}", (R * math.cos(a), R * math.sin(a)), textcoords="offset points", xytext=(8, 8))
    tri = np.radians([0, 120, 240, 0])
    top.plot(230 * np.cos(tri), 230 * np.sin(tri), "-", color="0.6")
    top.annotate("", (160, 0), (0, 0), arrowprops={"arrowstyle": "->", "lw": 2})
    top.annotate("", (0, 160), (0, 0), arrowprops={"arrowstyle": "->", "lw": 2})
    top.text(165, -25, "x (forward)")
    top.text(8, 168, "y (left)")
    top.text(-330, -330, "z up, out of the page; seen from above", fontsize=8)
    top.set_title("top view: motor 1 in front of the driver")
    top.set_aspect("equal")
    top.set_xlim(-360, 360)
    top.set_ylim(-360, 360)
    top.axis("off")
    # side view of leg 1: crank angle
    A = np.array([0.0, 0.0])
    for th, style, lab in ((0.0, "--", "0°: horizontal, pointing at O"), (math.radians(30), "-", "+30°: raised")):
        B = A + 90 * np.array([-math.cos(th), math.sin(th)])
        side.plot([A[0], B[0]], [A[1], B[1]], style, color="tab:blue", lw=3)
        side.text(B[0] - 85, B[1] + 6, lab, fontsize=9)
    side.plot(*A, "ko")
    side.text(4, -14, "A_n (motor axis)", fontsize=9)
    side.annotate("", (-60, 40), (-75, 0), arrowprops={"arrowstyle": "->", "connectionstyle": "arc3,rad=0.3"})
    side.text(-150, -40, "← towards O (the centre)", fontsize=9)
    side.set_title("crank angle m_n: + raises the crank")
    side.set_aspect("equal")
    side.set_xlim(-170, 60)
    side.set_ylim(-60, 90)
    side.axis("off")
    # seen from behind the seat: roll; and the nose for pitch
    t = math.radians(8)
    w = 230
    for ang, style in ((0.0, "--"), (t, "-")):
        y = np.array([w, -w])  # left, right
        z = -y * math.sin(-ang) if ang else np.zeros(2)
        front.plot(
            [-w * math.cos(ang), w * math.cos(ang)], [z[0], z[1]] if ang else [0, 0], style, color="tab:green", lw=3
        )
    front.text(-w - 10, 30, "left (y > 0)", fontsize=9)
    front.text(w - 90, -55, "right (y < 0)", fontsize=9)
    front.text(-w, 70, "roll +: the right side goes down\npitch +: the nose (x > 0) goes down", fontsize=10)
    front.text(-w, -110, "seen from behind the driver; heave + is up", fontsize=8)
    front.set_title("plate attitude (ISO 8855)")
    front.set_xlim(-280, 280)
    front.set_ylim(-130, 120)
    front.set_aspect("equal")
    front.axis("off")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    print(f"wrote {path}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--no-table", action="store_true")
    args = ap.parse_args()
    figure(ROOT / "docs" / "img" / "calibration_signs.png")
    if not args.no_table:
        print(table(args.seeds))


if __name__ == "__main__":
    main()
