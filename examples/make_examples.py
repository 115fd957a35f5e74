"""Regenerate examples/: start.png, goal.png, recipient.png, donor.mp4 and labels.json, and the
variants' examples/backgrounds/ and examples/agents/ (donor.mp4, recipient.png, labels.json;
backgrounds also start.png, goal.png and the goal's background.png for servo), and PushT's
pusht-start.png and pusht-goal.png (the env's start for seed 11, and where 8 random moves take the
agent from it; needs the .[pusht] extra), and DeepMind Control's dmc-start.png and dmc-goal.png (the
env's start for seed 3, and the frame 10 random torques take the arm to, as gen-data dmc makes an
episode; needs the .[dmc] extra).

The plain four are rendered by `clasp gen-data` (plain variant, seed 2026): the donor is a 10-step
test sequence, the recipient another sequence's first frame, and the goal lies 5 actions after
the start (reachable within servo's T = 5 steps). The variants' are rendered directly: held-out
backgrounds (the test pool), and for agents a donor with a training arm shape driving the
held-out arm. Run: python examples/make_examples.py
"""

import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from clasp_cli.data.labels import write_labels
from clasp_cli.media import write_image, write_video
from clasp_cli.sim.backgrounds import ProceduralBackgrounds
from clasp_cli.sim.reacher import Appearance, Reacher

HERE = Path(__file__).resolve().parent


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        subprocess.run(
            [
                sys.executable,
                "-m",
                "clasp_cli.cli",
                "gen-data",
                "--out",
                str(data),
                "--train",
                "1",
                "--test",
                "3",
                "--seq-len",
                "11",
                "--preview",
                "3",
                "--seed",
                "2026",
                "--workers",
                "1",
                "--json",
                str(Path(tmp) / "g.json"),
            ],
            check=True,
        )
        preview = data / "preview"
        items = json.loads((preview / "labels.json").read_text())["items"]
        shutil.copy(preview / "seq_000.mp4", HERE / "donor.mp4")
        shutil.copy(preview / "seq_001" / "frame_00.png", HERE / "recipient.png")
        shutil.copy(preview / "seq_002" / "frame_00.png", HERE / "start.png")
        shutil.copy(preview / "seq_002" / "frame_05.png", HERE / "goal.png")
        donor, start = items["seq_000.mp4"], items["seq_002"]
        labels = {
            "donor.mp4": donor,
            "recipient.png": items["seq_001/frame_00.png"],
            "start.png": items["seq_002/frame_00.png"],
            # The actions that lead from start.png to goal.png: `clasp predict` input, servo's answer.
            "goal.png": {**items["seq_002/frame_05.png"], "actions_from_start": start["actions"][:5]},
        }
        note = "goal.png is 5 actions after start.png: " + ", ".join(f"{u:.2f}" for u in start["actions"][:5])
        write_labels(HERE / "labels.json", labels, 64, note=note)
    variant_examples()


def _render(env: Reacher, start: float, actions: np.ndarray) -> tuple[np.ndarray, list[float]]:
    env.reset(start)
    frames, angles = [env.render()], [env.angle]
    for u in actions:
        angles.append(env.step(float(u)))
        frames.append(env.render())
    return np.stack(frames), [round(a, 4) for a in angles]


def variant_examples() -> None:
    rng = np.random.default_rng(2026)
    pool = ProceduralBackgrounds()
    donor_u, start_u = rng.uniform(0, 40, 10), rng.uniform(0, 40, 5)
    starts = rng.uniform(0, 360, 3)
    for variant, donor_look, donor_bg, recipient_bg in (
        ("backgrounds", Appearance(), 11, 42),
        ("agents", Appearance(0.6, 0.11), None, None),  # a training arm (0.6 long, 0.11 half-wide)
    ):
        folder = HERE / variant
        folder.mkdir(exist_ok=True)
        labels = {}
        with Reacher(donor_look, background=None if donor_bg is None else pool.get("test", donor_bg, 64)) as env:
            frames, angles = _render(env, starts[0], donor_u)
        write_video(folder / "donor.mp4", frames)
        labels["donor.mp4"] = {
            "angles": angles,
            "actions": np.round(donor_u, 4).tolist(),
            "arm_length_px": round(donor_look.length_px(64), 4),
        }
        scene = None if recipient_bg is None else pool.get("test", recipient_bg, 64)
        with Reacher(Appearance(), background=scene) as env:
            frames, angles = _render(env, starts[1], [])
            write_image(folder / "recipient.png", frames[0])
            labels["recipient.png"] = {"angles": angles, "arm_length_px": round(Appearance().length_px(64), 4)}
            if scene is not None:
                frames, angles = _render(env, starts[2], start_u)
                write_image(folder / "start.png", frames[0])
                write_image(folder / "goal.png", frames[-1])
                write_image(folder / "background.png", scene)
                labels["start.png"] = {"angles": angles[:1]}
                labels["goal.png"] = {"angles": angles[-1:], "actions_from_start": np.round(start_u, 4).tolist()}
        write_labels(folder / "labels.json", labels, 64, note=f"{variant} variant: held-out scene")


def pusht_examples() -> None:
    from clasp_cli.sim.pusht import PushTWorld

    with PushTWorld(64) as world:
        world.reset(11)
        write_image(HERE / "pusht-start.png", world.render())
        world.wander(11, 8)
        write_image(HERE / "pusht-goal.png", world.render())


def dmc_examples() -> None:
    from clasp_cli.sim.dmc import DMCWorld, explore

    with DMCWorld("reacher-easy", 64) as world:
        frames = explore(world, 3, 11)["frames"]
    write_image(HERE / "dmc-start.png", frames[0])
    write_image(HERE / "dmc-goal.png", frames[-1])


if __name__ == "__main__":
    main()
    pusht_examples()
    dmc_examples()
