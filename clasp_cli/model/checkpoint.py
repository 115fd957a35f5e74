"""Checkpoints: a directory with config.json and safetensors weights. No pickles, ever.

```
CKPT/config.json          {"kind": "clasp", "model": {...ModelConfig}, "train": {...}, "data": {...}}
CKPT/model.safetensors    weights and buffers
CKPT/optimizer.safetensors + CKPT/trainer.json    only in run folders, for --resume
```
Writes go to a temporary sibling folder that replaces the old one in two renames.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from clasp_cli.errors import ClaspError
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.config import ModelConfig
from clasp_cli.model.forward_inverse import ForwardInverse

KINDS = ("clasp",)


def _flat_optimizer(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    sd = opt.state_dict()
    tensors, scalars = {}, {}
    for pid, st in sd["state"].items():
        for k, v in st.items():
            if torch.is_tensor(v):
                tensors[f"{pid}.{k}"] = v.detach().cpu().contiguous()
            else:
                scalars[f"{pid}.{k}"] = v
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def _unflat_optimizer(opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], meta: dict) -> None:
    state: dict[int, dict] = {}
    for key, v in list(tensors.items()) + list(meta["scalars"].items()):
        pid, name = key.split(".", 1)
        state.setdefault(int(pid), {})[name] = v
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})


def save_checkpoint(
    path: Path,
    model: torch.nn.Module,
    config: dict,
    optimizer: torch.optim.Optimizer | None = None,
    trainer: dict | None = None,
    extra_files: dict[str, Path] | None = None,
) -> None:
    """Write a checkpoint directory atomically. `config` gets kind and model config added."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    save_file(state, str(tmp / "model.safetensors"))
    doc = {"kind": "clasp", **config, "model": model.cfg.to_dict()}
    (tmp / "config.json").write_text(json.dumps(doc, indent=2) + "\n")
    if optimizer is not None:
        tensors, meta = _flat_optimizer(optimizer)
        save_file(tensors, str(tmp / "optimizer.safetensors"))
        (tmp / "trainer.json").write_text(json.dumps({**(trainer or {}), "optimizer": meta}) + "\n")
    for name, src in (extra_files or {}).items():
        shutil.copy(src, tmp / name)
    old = path.with_name(f".{path.name}.old{os.getpid()}")
    if path.exists():
        os.replace(path, old)
    os.replace(tmp, path)
    if old.exists():
        shutil.rmtree(old)


def read_config(path: Path) -> dict:
    """A checkpoint's config.json, checked to be a clasp checkpoint."""
    path = Path(path)
    cfg_path = path / "config.json"
    if not path.is_dir():
        raise ClaspError(f"checkpoint {path} is not a folder")
    if not cfg_path.is_file() or not (path / "model.safetensors").is_file():
        missing = [n for n in ("config.json", "model.safetensors") if not (path / n).is_file()]
        raise ClaspError(f"checkpoint {path} is missing {', '.join(missing)}")
    try:
        doc = json.loads(cfg_path.read_text())
    except json.JSONDecodeError as e:
        raise ClaspError(f"checkpoint {path}: config.json is corrupt ({e})") from None
    if doc.get("kind") not in KINDS:
        raise ClaspError(f"checkpoint {path} is of kind {doc.get('kind')!r}, not a clasp video model")
    return doc


def load_weights(model: torch.nn.Module, path: Path) -> None:
    """Load a checkpoint directory's weights into a model built from its config."""
    try:
        model.load_state_dict(load_file(str(Path(path) / "model.safetensors")))
    except (RuntimeError, OSError, SafetensorError) as e:
        raise ClaspError(f"checkpoint {path} does not match its config ({str(e).splitlines()[0]})") from None


@torch.no_grad()
def warm_start(model: torch.nn.Module, path: Path) -> dict:
    """Start `model` from another checkpoint's weights (a curriculum, e.g. the plain reacher's model
    for the backgrounds variant). Tensors of equal shape are copied; a decoder layer that has gained
    skip inputs (more input channels, concatenated after its own) gets the old weights for its own
    channels and zeros for the skips, so the model starts out computing exactly what the old one did.
    Returns what was copied, widened and left at its initialisation."""
    src = load_file(str(Path(path) / "model.safetensors"))
    state = model.state_dict()
    copied, widened, fresh = [], [], []
    for name, t in state.items():
        s = src.get(name)
        if s is not None and s.shape == t.shape:
            t.copy_(s)
            copied.append(name)
        elif s is not None and s.dim() == 4 and s.shape[1:] == t.shape[1:] and s.shape[0] < t.shape[0]:
            t.zero_()
            t[: s.shape[0]] = s  # ConvTranspose2d weights are (in, out, k, k): the skips are the extra inputs
            widened.append(name)
        else:
            fresh.append(name)
    if not copied:
        raise ClaspError(f"--init {path}: no weight of that checkpoint fits this model")
    return {"from": str(path), "copied": len(copied), "widened": widened, "initialised": fresh}


def build_model(cfg: ModelConfig) -> CLASP | ForwardInverse:
    """The model a configuration describes: a CLASP video model (any variant) or Agrawal's baseline."""
    return ForwardInverse(cfg) if cfg.forward_inverse else CLASP(cfg)


def load_model(path: Path, device: str | torch.device = "cpu") -> tuple[CLASP | ForwardInverse, dict]:
    """Rebuild the model of a checkpoint directory (eval mode) and return it with its config."""
    doc = read_config(path)
    try:
        model = build_model(ModelConfig.from_dict(doc["model"]))
    except (ValueError, TypeError, KeyError) as e:
        raise ClaspError(f"checkpoint {path} has a config this clasp cannot build ({e})") from None
    load_weights(model, path)
    return model.to(device).eval(), doc


def load_trainer_state(path: Path, optimizer: torch.optim.Optimizer) -> dict:
    """Restore the optimizer of a run folder and return the trainer state (step, RNG states)."""
    path = Path(path)
    if not (path / "optimizer.safetensors").is_file() or not (path / "trainer.json").is_file():
        raise ClaspError(f"{path} has no optimizer state to resume from")
    trainer = json.loads((path / "trainer.json").read_text())
    _unflat_optimizer(optimizer, load_file(str(path / "optimizer.safetensors")), trainer.pop("optimizer"))
    return trainer
