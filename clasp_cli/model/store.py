"""Checkpoints as the commands use them: found by path or packaged name, loaded for a purpose,
copied to a new folder, and their action maps checked against the weights they were fit on.

The packaged checkpoints ship beside the package (clasp_cli/checkpoints/, or checkpoints/ in a
source tree) and are read-only: nothing clasp does writes into them.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path

import torch

from clasp_cli.device import resolve_device
from clasp_cli.errors import ClaspError, checked_numbers
from clasp_cli.files import atomic_folder
from clasp_cli.model.checkpoint import load_model, model_digest, read_config
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.forward_inverse import ForwardInverse
from clasp_cli.model.maps import ActionMaps, has_maps, load_maps

DEFAULT = "reacher-clasp"


def checkpoint_roots() -> list[Path]:
    """Folders searched for a packaged checkpoint name, in order ($CLASP_CHECKPOINTS first)."""
    here = Path(__file__).resolve().parent.parent
    roots = [here / "checkpoints", here.parent / "checkpoints"]
    if os.environ.get("CLASP_CHECKPOINTS"):
        roots.insert(0, Path(os.environ["CLASP_CHECKPOINTS"]))
    return roots


def resolve_checkpoint(spec: Path | str | None) -> Path:
    """A checkpoint folder from a path, a packaged name, or (None) the default packaged one."""
    if spec is not None and Path(spec).exists():
        return Path(spec)
    name = str(spec) if spec is not None else DEFAULT
    for root in checkpoint_roots():
        if (root / name).is_dir():
            return root / name
    if spec is not None:
        raise ClaspError(f"checkpoint not found: {spec}")
    raise ClaspError(f"the packaged checkpoint {DEFAULT!r} is not installed; pass --checkpoint")


def is_packaged(path: Path) -> bool:
    """Whether a checkpoint folder is one of the named ones clasp finds by itself (never written to)."""
    path = Path(path).resolve()
    return any(path.is_relative_to(root.resolve()) for root in checkpoint_roots() if root.is_dir())


def packaged(names: tuple[str, ...]) -> list[Path]:
    """Those of the named packaged checkpoints that are installed (at least one)."""
    found = []
    for name in names:
        try:
            found.append(resolve_checkpoint(name))
        except ClaspError:
            continue
    if not found:
        raise ClaspError("none of the packaged checkpoints is installed; pass --checkpoint")
    return found


# The DeepMind Control tasks whose checkpoints ship, and their names' prefix (PREFIX-clasp, …).
PACKAGED_DMC = {"reacher-easy": "dmc-reacher", "finger-turn_easy": "dmc-finger"}


def dmc_checkpoints(given: list[str] | None, task: str, kinds: tuple[str, ...]) -> list[str | Path]:
    """The checkpoints given, or else those of the packaged models of `kinds` (clasp, baseline,
    supervised) that learned `task` and are installed; a one-line refusal for a task none learned."""
    if given:
        return list(given)
    if task not in PACKAGED_DMC:
        raise ClaspError(
            f"no packaged checkpoint learned {task}: give --checkpoint RUN/last, a model trained on "
            f"`clasp gen-data --dataset dmc --task {task}`"
        )
    return list(packaged(tuple(f"{PACKAGED_DMC[task]}-{kind}" for kind in kinds)))


def checkpoint_name(path: Path) -> str:
    """A checkpoint's name in tables: its folder, or the run folder of a run's last/."""
    return path.parent.name if path.name == "last" else path.name


def load(checkpoint: str | Path | None, device: str, need: str = "") -> tuple[CLASP | ForwardInverse, Path]:
    """A model from a checkpoint path or packaged name; `need` names what the command needs of it
    ("latent": a posterior over z, "video": a decoder)."""
    path = resolve_checkpoint(checkpoint)
    model, _ = load_model(path, resolve_device(device))
    if need == "latent" and model.cfg.labeled:
        raise ClaspError(f"checkpoint {path} is a labeled baseline: it has no latent z to transplant or map")
    if need == "video" and model.cfg.forward_inverse:
        raise ClaspError(f"checkpoint {path} is the forward/inverse model: it predicts features, not video")
    return model, path


def fit_map_command(path: Path, labeled: int | None = None) -> str:
    """The fit-map command that (re)fits a checkpoint's map: on the data it was trained on where
    that folder still exists, with no more labeled sequences than its training split holds (a
    packaged checkpoint's refit goes to a new folder by itself)."""
    data = read_config(path)["data"]
    root = data.get("root")
    if data.get("action_dim") == 0:  # trained on unlabeled video: the map needs other, labeled data
        return f"clasp fit-map --checkpoint {path} --data LABELED_DIR --labeled N"
    n = min(labeled or 100, int(data.get("counts", {}).get("train", 100)))
    return f"clasp fit-map --checkpoint {path} --data {root if root and Path(root).is_dir() else 'DIR'} --labeled {n}"


def map_hint(path: Path) -> str:
    """How to give a checkpoint an action map: the command, and where labels come from when the
    data it was trained on had none."""
    hint = f"run `{fit_map_command(path)}`"
    root = read_config(path)["data"].get("root")
    if read_config(path)["data"].get("action_dim") == 0:
        hint += (
            f" on labeled data of the same camera: {root} has no labels (a LeRobot dataset's action or "
            "state, see --labels in `clasp train --help`; or a labels.json beside a folder of videos, "
            '{"format": "clasp-video-labels", "episodes": {"VIDEO": [[dx, dy], ...]}})'
        )
    return hint


def map_staleness(path: Path, doc: dict) -> str | None:
    """A note when a checkpoint's map was fit on other weights than those now in it."""
    digest = doc.get("model_sha256")
    if digest is None or digest == model_digest(path):
        return None
    was, now = doc.get("model_step"), read_config(path).get("step")
    steps = f" (of step {was}; the model is at step {now})" if was is not None and now is not None else ""
    return f"the action map is stale{steps}: refit it with `{fit_map_command(path, doc.get('labeled'))}`"


def load_predictor(
    checkpoint: str | Path | None, device: str, need: str = ""
) -> tuple[CLASP | ForwardInverse, ActionMaps | None, Path, dict]:
    """A model, its action map (None for the labeled baselines), its path, and what the map knows:
    the trained action range, the labeled count, and `notes` (a stale map)."""
    model, path = load(checkpoint, device, need)
    if model.cfg.labeled:
        doc = read_config(path)
        labeled = doc["train"].get("labeled") or doc["data"].get("counts", {}).get("train", "all")
        key = "action_range_deg" if "action_range_deg" in doc["data"] else "action_range"
        bounds = checked_numbers(doc["data"].get(key), f"{path}/config.json: {key}").tolist()
        return model, None, path, {key: bounds, "labeled": labeled, "notes": []}
    if not has_maps(path):
        raise ClaspError(f"checkpoint {path} has no action map: {map_hint(path)}")
    maps, doc = load_maps(path, resolve_device(device))
    stale = map_staleness(path, doc)
    return model, maps, path, {**doc, "notes": [stale] if stale else []}


def copy_checkpoint(src: Path, dst: Path, add: Callable[[Path], None]) -> None:
    """Copy a checkpoint's model files (not a run's optimizer state or an old map) to a new folder,
    let `add` write into it, and only then give it its name: a failure leaves nothing behind."""
    skip = {"optimizer.safetensors", "trainer.json", "map.json", "map.safetensors"}
    with atomic_folder(dst) as tmp:
        for f in Path(src).iterdir():
            if f.is_file() and f.name not in skip:
                shutil.copy(f, tmp / f.name)
        add(tmp)


def check_size(image_size: int, model: torch.nn.Module, path: Path) -> None:
    """A checkpoint must take the dataset's frame size."""
    if model.cfg.image_size != image_size:
        raise ClaspError(f"checkpoint {path} is for {model.cfg.image_size}px frames, the dataset has {image_size}px")
