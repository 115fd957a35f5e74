"""The paper preset's training step against the reference SVG-LP code's, alternated in one run.

python benchmarks/reference_svg.py --svg DIR [--steps 6] [--threads 0] [--batch 16]

DIR is a checkout of the public SVG code (Denton & Fergus 2018: train_svg_lp.py, utils.py,
models/). Its training script runs as it is but for the device: `.cuda()` is made a no-op and its
CUDA tensor type the CPU's, its dataset is replaced by random videos of the same shape (its
loaders need the real data), its progress bar is one that stops it, and the imports only its
plotting and metrics use (sklearn, skimage, scipy, matplotlib, torchvision, imageio) are stubbed
where they are not installed. Its
sizes are set to the paper preset's: DCGAN 64×64 encoder and decoder, g 128, z 10, LSTMs 2×256,
5 + 10 frames, batch 16. The script stops at its first training step; from there its own
`train(x)` is timed, step by step, against this project's paper-preset step in fp32 (the layout
before this round) and channels_last (the default). Prints JSON: s/step (median), GFLOP/step, and
the speedup of each of ours over the reference.
"""

import argparse
import importlib.util
import json
import os
import sys
import tempfile
import time
import types
from pathlib import Path

import torch
from torch.utils.flop_counter import FlopCounterMode
from train_step import Variant  # benchmarks/, beside this script

from clasp_cli.model.config import build_config

STUBBED = ("sklearn", "skimage", "scipy", "matplotlib", "torchvision", "imageio")


class _Ready(Exception):
    """Raised at the reference script's first progress-bar update: its step is set up."""


class _Stub(types.ModuleType):
    """A module whose every attribute is a stub too: `from X.Y import Z`, `X.use(...)`."""

    def __getattr__(self, name: str):
        if name.startswith("__"):
            raise AttributeError(name)
        return _Stub(f"{self.__name__}.{name}")

    def __call__(self, *args, **kwargs):
        return self


class _StubFinder:
    """Import hook: the reference's plotting/metric dependencies, where absent, as stubs."""

    @staticmethod
    def find_spec(name, path=None, target=None):
        if name.split(".")[0] not in STUBBED or any(f.find_spec(name, path) for f in sys.meta_path[1:]):
            return None
        return importlib.util.spec_from_loader(name, loader=_StubFinder)

    @staticmethod
    def create_module(spec):
        module = _Stub(spec.name)
        module.__path__ = []  # a package, so that its submodules import too
        return module

    @staticmethod
    def exec_module(module):
        pass


class _Videos(torch.utils.data.Dataset):
    """Random (T, H, W, C) sequences in [0, 1], the layout the reference's BAIR loader yields."""

    def __init__(self, n: int, t: int, size: int) -> None:
        self.n, self.t, self.size = n, t, size

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> torch.Tensor:
        g = torch.Generator().manual_seed(i)
        return torch.rand(self.t, self.size, self.size, 3, generator=g)


def reference_step(svg: Path, batch: int, seq: int) -> dict:
    """Run the reference training script up to its first step; its namespace (`train`, the batches)."""
    sys.meta_path.insert(0, _StubFinder)
    progressbar = types.ModuleType("progressbar")

    class Bar:
        def __init__(self, **kwargs) -> None:
            pass

        def start(self):
            return self

        def update(self, i: int) -> None:
            raise _Ready

    progressbar.ProgressBar = Bar
    sys.modules["progressbar"] = progressbar  # always ours: it is what stops the script at its first step
    # The device: the reference moves everything to CUDA.
    torch.nn.Module.cuda = lambda self, *a, **k: self
    torch.Tensor.cuda = lambda self, *a, **k: self
    torch.cuda.FloatTensor = torch.FloatTensor
    sys.path.insert(0, str(svg))
    import utils  # the reference's

    utils.load_dataset = lambda opt, sequential=None: (_Videos(64, seq, 64), _Videos(64, seq, 64))
    log_dir = tempfile.TemporaryDirectory(prefix="svg-ref-")  # its log folders, removed with it
    sys.argv = [
        "train_svg_lp.py", "--model", "dcgan", "--dataset", "bair", "--image_width", "64", "--channels", "3",
        "--batch_size", str(batch), "--g_dim", "128", "--z_dim", "10", "--rnn_size", "256", "--rnn_layers", "2",
        "--n_past", "5", "--n_future", str(seq - 5), "--data_threads", "0", "--lr", "2e-4", "--log_dir", log_dir.name,
    ]  # fmt: skip
    ns: dict = {"__name__": "__main__", "__file__": str(svg / "train_svg_lp.py")}
    stdout, sys.stdout = sys.stdout, open(os.devnull, "w")  # its option printout
    try:
        exec(compile((svg / "train_svg_lp.py").read_text(), "train_svg_lp.py", "exec"), ns)
    except _Ready:
        pass
    finally:
        sys.stdout.close()
        sys.stdout = stdout
    ns["_log_dir"] = log_dir  # kept alive while the namespace is
    return ns


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--svg", type=Path, required=True, help="a checkout of the reference SVG code")
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--batch", type=int, default=16)
    args = ap.parse_args()
    if not (args.svg / "train_svg_lp.py").is_file():
        raise SystemExit(f"{args.svg} has no train_svg_lp.py: pass a checkout of the SVG code")
    if args.threads:
        torch.set_num_threads(args.threads)
    cfg, tcfg = build_config("paper", "clasp")
    ref = reference_step(args.svg, args.batch, cfg.seq_len)
    ours = [Variant(name, cfg, tcfg.lr) for name in ("fp32", "channels_last")]
    gen = torch.Generator().manual_seed(0)
    batches = [torch.rand(args.batch, cfg.seq_len, 3, cfg.image_size, cfg.image_size, generator=gen) for _ in range(2)]

    def ref_step() -> float:
        x = next(ref["training_batch_generator"])
        t0 = time.perf_counter()
        ref["train"](x)
        return time.perf_counter() - t0

    def round_of_steps(i: int) -> dict[str, float]:
        return {"reference": ref_step(), **{v.name: v.step(batches[i % 2], i)[0] for v in ours}}

    times: dict[str, list[float]] = {"reference": [], **{v.name: [] for v in ours}}
    round_of_steps(0)  # warm-up
    for i in range(1, args.steps + 1):
        for name, dt in round_of_steps(i).items():
            times[name].append(dt)
    flops = {}
    for name, fn in [("reference", ref_step), *[(v.name, lambda v=v: v.step(batches[0], 0)) for v in ours]]:
        with FlopCounterMode(display=False) as fc:
            fn()
        flops[name] = fc.get_total_flops() / 1e9
    med = {k: sorted(v)[len(v) // 2] for k, v in times.items()}
    print(
        json.dumps(
            {
                "batch": args.batch,
                "frames": cfg.seq_len,
                "threads": torch.get_num_threads(),
                "steps": args.steps,
                **{
                    name: {
                        "s_per_step_median": round(med[name], 3),
                        "gflop_per_step": round(flops[name], 1),
                        "gflop_per_s": round(flops[name] / med[name], 1),
                        "speedup_over_reference": round(med["reference"] / med[name], 3),
                    }
                    for name in times
                },
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
