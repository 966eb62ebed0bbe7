"""Write the project's own sample data: a skeleton, two clips, obstacles, a target file.

Run from anywhere: ``python data/make_sample.py``. Everything here is synthetic and made
by this script (nothing is copied from the CMU database), but it uses CMU bone names,
hierarchy and dof sets, so the same pipelines run on it and on CMU clips.

- clips/90.asf: a humanoid (units length 0.45 like CMU, ~1.7 m tall), facing +Z, Y up
- clips/90_01.amc: a 2 s walk at 1 m/s (legs from an analytic two-link IK of planted
  foot paths, with 3 cm of deliberate stance slip so foot-skate cleanup has work to do)
- clips/90_02.amc: a 2 s standing reach with the left hand
- skeletons/tall.asf: 90.asf with femur and tibia 20% longer
- obstacles/table.obj, obstacles/ball.stl: meshes placed near the reach
- targets/lhand.csv: a per-frame lhand path (frame,x,y,z in metres)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from retarget.acclaim import write_amc, write_asf  # noqa: E402
from retarget.kinematics import motion_fk  # noqa: E402
from retarget.skeleton import Motion, Skeleton  # noqa: E402

UNITS_LENGTH = 0.45
M_PER_UNIT = 0.0254 / UNITS_LENGTH
FPS = 120.0

# name, parent, vector in metres at rest, axis (deg, XYZ), dofs, limits (deg)
_FULL = ((-160, 20), (-70, 70), (-60, 70))
BONES = [
    ("lhipjoint", "root", (0.09, -0.05, 0.0), (0, 0, 0), (), ()),
    ("lfemur", "lhipjoint", (0.0, -0.42, 0.0), (0, 0, 0), ("rx", "ry", "rz"), _FULL),
    ("ltibia", "lfemur", (0.0, -0.41, 0.0), (0, 0, 0), ("rx",), ((-10, 170),)),
    ("lfoot", "ltibia", (0.0, -0.05, 0.12), (0, 0, 0), ("rx", "rz"), ((-45, 90), (-70, 20))),
    ("ltoes", "lfoot", (0.0, 0.0, 0.06), (0, 0, 0), ("rx",), ((-90, 20),)),
    ("rhipjoint", "root", (-0.09, -0.05, 0.0), (0, 0, 0), (), ()),
    ("rfemur", "rhipjoint", (0.0, -0.42, 0.0), (0, 0, 0), ("rx", "ry", "rz"), ((-160, 20), (-70, 70), (-70, 60))),
    ("rtibia", "rfemur", (0.0, -0.41, 0.0), (0, 0, 0), ("rx",), ((-10, 170),)),
    ("rfoot", "rtibia", (0.0, -0.05, 0.12), (0, 0, 0), ("rx", "rz"), ((-45, 90), (-20, 70))),
    ("rtoes", "rfoot", (0.0, 0.0, 0.06), (0, 0, 0), ("rx",), ((-90, 20),)),
    ("lowerback", "root", (0.0, 0.12, -0.01), (0, 0, 0), ("rx", "ry", "rz"), ((-20, 45), (-30, 30), (-30, 30))),
    ("upperback", "lowerback", (0.0, 0.12, 0.0), (0, 0, 0), ("rx", "ry", "rz"), ((-20, 45), (-30, 30), (-30, 30))),
    ("thorax", "upperback", (0.0, 0.12, 0.0), (0, 0, 0), ("rx", "ry", "rz"), ((-20, 45), (-30, 30), (-30, 30))),
    ("lowerneck", "thorax", (0.0, 0.08, 0.01), (0, 0, 0), ("rx", "ry", "rz"), ((-20, 45), (-30, 30), (-30, 30))),
    ("upperneck", "lowerneck", (0.0, 0.07, 0.0), (0, 0, 0), ("rx", "ry", "rz"), ((-20, 45), (-30, 30), (-30, 30))),
    ("head", "upperneck", (0.0, 0.10, 0.01), (0, 0, 0), ("rx", "ry", "rz"), ((-20, 45), (-30, 30), (-30, 30))),
    ("lclavicle", "thorax", (0.16, 0.04, 0.0), (0, 0, -10), ("ry", "rz"), ((-20, 10), (-20, 0))),
    ("lhumerus", "lclavicle", (0.28, 0.0, 0.0), (0, 0, -10), ("rx", "ry", "rz"), ((-60, 90), (-90, 90), (-120, 90))),
    ("lradius", "lhumerus", (0.25, 0.0, 0.0), (90, 90, 0), ("rx",), ((-10, 170),)),
    ("lwrist", "lradius", (0.08, 0.0, 0.0), (0, 0, 0), ("ry",), ((-180, 0),)),
    ("lhand", "lwrist", (0.07, 0.0, 0.0), (0, 0, 0), ("rx", "rz"), ((-90, 90), (-20, 20))),
    ("lfingers", "lhand", (0.05, 0.0, 0.0), (0, 0, 0), ("rx",), ((0, 90),)),
    ("lthumb", "lwrist", (0.035, 0.0, 0.035), (0, 0, 0), ("rx", "rz"), ((-45, 45), (-45, 45))),
    ("rclavicle", "thorax", (-0.16, 0.04, 0.0), (0, 0, 10), ("ry", "rz"), ((-10, 20), (0, 20))),
    ("rhumerus", "rclavicle", (-0.28, 0.0, 0.0), (0, 0, 10), ("rx", "ry", "rz"), ((-60, 90), (-90, 90), (-90, 120))),
    ("rradius", "rhumerus", (-0.25, 0.0, 0.0), (90, -90, 0), ("rx",), ((-10, 170),)),
    ("rwrist", "rradius", (-0.08, 0.0, 0.0), (0, 0, 0), ("ry",), ((0, 180),)),
    ("rhand", "rwrist", (-0.07, 0.0, 0.0), (0, 0, 0), ("rx", "rz"), ((-90, 90), (-20, 20))),
    ("rfingers", "rhand", (-0.05, 0.0, 0.0), (0, 0, 0), ("rx",), ((0, 90),)),
    ("rthumb", "rwrist", (-0.035, 0.0, 0.035), (0, 0, 0), ("rx", "rz"), ((-45, 45), (-45, 45))),
]


def make_skeleton(leg_scale: float = 1.0) -> Skeleton:
    names = ["root"] + [b[0] for b in BONES]
    parents = [-1] + [names.index(b[1]) for b in BONES]
    direction, length = [np.zeros(3)], [0.0]
    for name, _, vec, *_ in BONES:
        v = np.array(vec, float) / M_PER_UNIT
        if name[1:] in ("femur", "tibia"):
            v = v * leg_scale
        n = float(np.linalg.norm(v))
        direction.append(np.round(v / n, 6))
        length.append(round(n, 5))
    return Skeleton(
        names=tuple(names), parents=np.array(parents), direction=np.array(direction), length=np.array(length),
        axis_values=np.array([(0, 0, 0)] + [b[3] for b in BONES], float),
        axis_order=("XYZ",) * len(names), dofs=(("tx", "ty", "tz", "rx", "ry", "rz"),) + tuple(b[4] for b in BONES),
        dof_limits=((),) + tuple(tuple((float(a), float(c)) for a, c in b[5]) for b in BONES),
        position=np.zeros(3), units_length=UNITS_LENGTH, name="retarget-sample",
        documentation=("synthetic sample skeleton written by data/make_sample.py",),
        ids=(None,) + tuple(str(i) for i in range(1, len(BONES) + 1)),
    )


def _leg_angles(hip, ankle, a, b):
    """Sagittal two-link IK: femur rx, tibia rx [rad] putting the ankle at ``ankle``.

    hip, ankle : (T, 3) [m]; a, b : thigh and shin lengths [m]
    """
    d = ankle - hip
    r = np.minimum(np.hypot(d[:, 1], d[:, 2]), 0.995 * (a + b))
    knee = np.pi - np.arccos(np.clip((a * a + b * b - r * r) / (2 * a * b), -1, 1))
    beta = np.arccos(np.clip((a * a + r * r - b * b) / (2 * a * r), -1, 1))
    phi = np.arctan2(d[:, 2], -d[:, 1]) + beta  # thigh angle forward of straight down
    return -phi, knee  # rx > 0 swings a downward bone backward (-Z)


def _blank(sk: Skeleton, frames: int):
    """Frame times [s], zero angles (T, J, 3) and zero root (T, 3)."""
    return np.arange(frames) / FPS, np.zeros((frames, sk.n_bones, 3)), np.zeros((frames, 3))


def _leg(sk: Skeleton):
    """Thigh and shin lengths [m] and the ankle's height [m] when the foot is flat on the floor."""
    a = sk.length[sk.bone("lfemur")] * M_PER_UNIT
    b = sk.length[sk.bone("ltibia")] * M_PER_UNIT
    ankle_h = -sk.direction[sk.bone("lfoot"), 1] * sk.length[sk.bone("lfoot")] * M_PER_UNIT + 0.01
    return a, b, ankle_h


def make_walk(sk: Skeleton, frames: int = 240, speed: float = 1.0, period: float = 1.0, slip: float = 0.03) -> Motion:
    t, ang, root = _blank(sk, frames)
    a, b, ankle_h = _leg(sk)
    stride = speed * period
    duty = 0.6
    hip_z = speed * t
    ankles, stance = {}, {}
    for side, phase0 in (("l", 0.0), ("r", 0.5)):
        u = (t / period + phase0) % 1.0  # 0..duty stance, duty..1 swing
        cycle = np.floor(t / period + phase0)
        # Stance: the foot stays near where it landed (centre under the hip at mid-stance),
        # but for a deliberate slip; swing: an eased arc to the next landing.
        land_z = (cycle - phase0) * stride + 0.5 * duty * stride
        z = np.where(u < duty, land_z + slip * (u / duty - 0.5),
                     land_z + 0.5 * slip + (stride - slip) * (0.5 - 0.5 * np.cos(np.pi * (u - duty) / (1 - duty))))
        y = np.where(u < duty, ankle_h, ankle_h + 0.08 * np.sin(np.pi * (u - duty) / (1 - duty)))
        ankles[side] = np.stack([np.zeros(frames), y, z], axis=1)
        stance[side] = u < duty
    # The hip vaults over the stance leg(s) like an inverted pendulum, knee nearly straight.
    reach = 0.97 * (a + b)
    lift = [np.where(stance[s_], np.sqrt(np.maximum(reach ** 2 - (hip_z - ankles[s_][:, 2]) ** 2, 0.0)), np.inf)
            for s_ in "lr"]
    hip_y = ankle_h + np.minimum(*lift)
    hip_y = np.convolve(np.pad(hip_y, 6, mode="edge"), np.ones(13) / 13, mode="valid")  # soften the hand-over
    root_y = hip_y + 0.05
    root[:, 1] = root_y / M_PER_UNIT
    root[:, 2] = hip_z / M_PER_UNIT
    hip = np.stack([np.zeros(frames), hip_y, hip_z], axis=1)
    for side, phase0 in (("l", 0.0), ("r", 0.5)):
        fr, kn = _leg_angles(hip, ankles[side], a, b)
        ang[:, sk.bone(side + "femur"), 0] = fr
        ang[:, sk.bone(side + "tibia"), 0] = kn
        ang[:, sk.bone(side + "foot"), 0] = -(fr + kn)
        swing = np.sin(2 * np.pi * (t / period + phase0))
        sign = 1 if side == "l" else -1
        ang[:, sk.bone(side + "humerus"), 2] = np.deg2rad(-sign * 70)
        ang[:, sk.bone(side + "humerus"), 1] = np.deg2rad(18 * swing)
        ang[:, sk.bone(side + "radius"), 0] = np.deg2rad(15 + 8 * (1 + swing))
    ang[:, sk.bone("lowerback"), 1] = np.deg2rad(4 * np.sin(2 * np.pi * t / period))
    ang[:, sk.bone("head"), 0] = np.deg2rad(-3)
    return _motion(sk, root, ang)


def make_reach(sk: Skeleton, frames: int = 240) -> Motion:
    t, ang, root = _blank(sk, frames)
    a, b, ankle_h = _leg(sk)
    root[:, 1] = (ankle_h + 0.05 + 0.99 * (a + b) - 0.01 * np.sin(np.pi * t / t[-1])) / M_PER_UNIT
    # Reach: 0 at rest, 1 at full reach on frames ~100-160, back to 0.
    s = np.clip(np.minimum((t - 0.3) / 0.5, (1.9 - t) / 0.5), 0, 1)
    s = 0.5 - 0.5 * np.cos(np.pi * s)
    ang[:, sk.bone("lhumerus"), 2] = np.deg2rad(-70 * (1 - s) - 10 * s)
    ang[:, sk.bone("lhumerus"), 1] = np.deg2rad(-75 * s)
    ang[:, sk.bone("lradius"), 0] = np.deg2rad(20 - 12 * s)
    ang[:, sk.bone("rhumerus"), 2] = np.deg2rad(70)
    ang[:, sk.bone("rradius"), 0] = np.deg2rad(15)
    ang[:, sk.bone("lowerback"), 0] = np.deg2rad(8 * s)
    ang[:, sk.bone("thorax"), 1] = np.deg2rad(-6 * s)
    # Legs: straight stance, a little knee give at full reach, feet kept flat.
    for side in "lr":
        ang[:, sk.bone(side + "tibia"), 0] = np.deg2rad(4 + 4 * s)
        ang[:, sk.bone(side + "femur"), 0] = np.deg2rad(-2 - 2 * s)
        ang[:, sk.bone(side + "foot"), 0] = -(ang[:, sk.bone(side + "tibia"), 0] + ang[:, sk.bone(side + "femur"), 0])
    # Stand on the floor: the lowest foot point 1 cm up on every frame, as in the walk.
    feet = [sk.bone(n) for n in ("lfoot", "ltoes", "rfoot", "rtoes")]
    low = (motion_fk(sk, Motion(root, ang)).end[:, feet, 1] * M_PER_UNIT).min(axis=1)
    root[:, 1] -= (low - 0.01) / M_PER_UNIT
    return _motion(sk, root, ang)


def _motion(sk, root, ang) -> Motion:
    order = tuple(j for j in range(sk.n_bones) if sk.dofs[j])
    m = Motion(root=root, angles=ang, fps=FPS, bone_order=order,
               header=("# synthetic sample clip written by data/make_sample.py",))
    # Round to 6 decimals in degrees (like real files) so the AMC text stays short.
    deg = np.round(np.rad2deg(m.angles), 6)
    return m.with_changes(angles=np.deg2rad(deg), root=np.round(m.root, 6))


def main(out: Path = HERE) -> None:
    import trimesh

    sk = make_skeleton()
    write_asf(sk, out / "clips" / "90.asf")
    write_asf(make_skeleton(leg_scale=1.2), out / "skeletons" / "tall.asf")
    walk = make_walk(sk)
    reach = make_reach(sk)
    write_amc(walk, sk, out / "clips" / "90_01.amc")
    write_amc(reach, sk, out / "clips" / "90_02.amc")
    # Obstacles near the reach: a table in front of the performer, a ball by the hand path.
    top = trimesh.creation.box(extents=(0.9, 0.04, 0.6))
    top.apply_translation((0.2, 0.74, 0.65))
    legs = [trimesh.creation.box(extents=(0.04, 0.72, 0.04)) for _ in range(4)]
    for leg, (x, z) in zip(legs, [(-0.2, 0.4), (0.6, 0.4), (-0.2, 0.9), (0.6, 0.9)]):
        leg.apply_translation((x, 0.36, z))
    table = trimesh.util.concatenate([top] + legs)
    (out / "obstacles").mkdir(parents=True, exist_ok=True)
    table.export(out / "obstacles" / "table.obj")
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    ball.export(out / "obstacles" / "ball.stl")
    # A per-frame lhand path: the clip's own hand on frames 100-160, raised by 5 cm.
    pose = motion_fk(sk, reach)
    hand = pose.end[:, sk.bone("lhand")] * M_PER_UNIT
    rows = ["frame,x,y,z"] + [f"{f},{hand[f, 0]:.6f},{hand[f, 1] + 0.05:.6f},{hand[f, 2]:.6f}" for f in range(100, 161)]
    (out / "targets").mkdir(parents=True, exist_ok=True)
    (out / "targets" / "lhand.csv").write_text("\n".join(rows) + "\n")
    print(f"wrote sample data under {out}")
    print(f"  reach: lhand at frame 130 = {np.round(hand[130], 3).tolist()} m")
    toes = motion_fk(sk, walk).end[:, sk.bone("ltoes")] * M_PER_UNIT
    print(f"  walk: ltoes height range {toes[:, 1].min():.3f}..{toes[:, 1].max():.3f} m, root z 0..{walk.root[-1, 2] * M_PER_UNIT:.2f} m")


if __name__ == "__main__":
    main()
