"""Model and training configuration: plain data, saved into every checkpoint's config.json.

The defaults are what ships: the objective that made z the action on the reacher, at the cpu
preset's sizes. `PRESETS` change sizes and schedules; `OBJECTIVES` name the paper's objective."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Literal, get_args

from clasp_cli.device import PRECISIONS

Kind = Literal["clasp", "baseline", "supervised", "agrawal"]
MODEL_KINDS: tuple[str, ...] = get_args(Kind)
OUTPUTS = ("draw", "move", "carry")


@dataclass
class ModelConfig:
    """Everything needed to rebuild a model: CLASP, its baseline, or a labeled baseline."""

    # clasp: the composable model; baseline: Denton & Fergus (no composition); supervised: after
    # Oh et al. 2015, the true action drives the generator and multiplies its output; agrawal:
    # the forward/inverse model after Agrawal et al. 2016 (model/forward_inverse.py), no decoder.
    kind: Kind = "clasp"
    image_size: int = 64
    widths: tuple[int, ...] = (16, 32, 64, 128)  # encoder/decoder channels per resolution
    g_dim: int = 128  # dim of CNN_e(x), paper App. B
    z_dim: int = 10
    lstm_hidden: int = 256
    lstm_layers: int = 2
    infer_hidden: tuple[int, ...] = (256, 128)  # MLP_infer
    comp_hidden: tuple[int, ...] = (32, 32)  # MLP_comp
    comp_len: int = 4  # C: ν_j composes z_1 … z_jC and is decoded from frame 0 to frame jC
    # The number of those composed frames, the first ones (0: every jC in the sequence). Where
    # frames are carried, one carry moves a pixel at most kernel_size // 2: a composition is
    # decoded by one, so it must stay within that reach (docs/pusht.md).
    comp_frames: int = 0
    # L_comp weighs each composed frame as much as one predicted frame, as the paper's sum over
    # frames does, instead of as much as all of them together (both terms averaged over their own
    # frames). With one composed frame among fourteen, that share taught a carried decoder to erase
    # the agent rather than carry it (docs/pusht.md).
    comp_per_frame: bool = False
    # The paper's β_z = 1e-2 leaves z carrying the pose here; 1.0 (in our units: a summed-pixel
    # likelihood) makes it the action (docs/experiments.md).
    beta_z: float = 1.0
    beta_nu: float = 1e-8
    # Steps over which β_z, and z's sampling noise with it, rise from 0 to their values (0: none):
    # training starts as an autoencoder, z = μ, and becomes the paper's VAE. Where frames are
    # carried, z pays only once the masks pick the agent up, and they pick it up only once z says
    # where it goes; from a noisy z that says little, the decoder learns to ignore it (docs/pusht.md).
    beta_warmup: int = 0
    # The generator trains on z = μ + this·σ·ε (1: a sample of q(z), the paper's; the KL is q(z)'s).
    sample_noise: float = 1.0
    # Nats of KL_z a transition that cost nothing (free bits, Kingma et al. 2016): below them the KL
    # sends no gradient; above them the objective is the paper's. Where frames are carried, a z that
    # says a small agent's move only roughly is worth little (the decoder hedges, and blurs), so it
    # was emptied before the decoder learned to carry the agent (docs/pusht.md). 0: none.
    kl_free: float = 0.0
    # The paper appends a bit telling the generator a latent is a composed ν (1) or a z (0). Off,
    # ν is read as a z, so a composition must live in the same space as one action.
    comp_indicator: bool = False
    # ν_j is the sum z_1 + … + z_jC instead of MLP_comp's fold: moves made one after the other add,
    # and a z that is where its step ends cannot compose by passing the last latent on. Measured: no
    # change on PushT beyond a seed's spread; reacher-easy's z stayed the pose (docs/experiments.md).
    comp_sum: bool = False
    # L_comp's error trains q(z) (and MLP_comp) only, not the generator or decoder (the encoder only
    # where q(z) reads its encodings). Weighed as all the predicted frames, the composed frame made
    # PushT's z say the move better and the prediction worse; kept from the decoder, neither
    # (docs/experiments.md).
    comp_latents_only: bool = False
    # The reconstructions of the autoregressive steps (after the conditioning frames) train the
    # generator but send no gradient into q(z): a pose hint in z that corrects the rollout's drift
    # then earns nothing, and z is shaped by the teacher-forced steps and composition only.
    teacher_posterior: bool = True
    # z also multiplies the generator's output, as the supervised model's action does (Oh et al.'s
    # transformation), instead of entering only as an input of the LSTM: the move reaches the
    # kernels that carry the agent in one product, not through two LSTM layers (docs/pusht.md).
    latent_transform: bool = False
    skips: bool = False  # decoder skip connections from the first frame (static textured scenes)
    # How a predicted frame is made. draw: decoded from the generator's state alone (SVG). move: the
    # previous frame's pixels moved by `move_kernels` kernels of `kernel_size` px and composited by
    # masks that the decoder places from that frame's features (CDNA), so that a small agent moves
    # as a whole instead of being redrawn from a global state (docs/pusht.md). carry: the kernels
    # carry what masks pick up where it is in the previous frame, over that frame (model/networks.py).
    output: str = "draw"
    move_kernels: int = 2
    kernel_size: int = 17
    whole_pixel_moves: bool = True  # moves by whole pixels: sub-pixel blends blur an agent away
    # Carried frames: each kernel is a rigid motion of the plane (a turn and a shift, after Finn et
    # al.'s STP) instead of a whole-pixel shift, so that a link turning about its joint is carried
    # in one piece; sampled bilinearly in training, at the nearest pixel when the masks are rounded.
    rigid_carry: bool = False
    # When the model predicts (not in training), each mask of moved or carried frames says yes or
    # no per pixel: half-carried pixels compound over a rollout into haze (model/networks.py).
    round_masks: bool = False
    # After the conditioning frames the generator reads the encoding of the frame it predicted
    # before (Denton & Fergus's recurrence), not its own previous output (the paper's, which saves
    # that encoding): where frames are carried, the next move is then read from where the carried
    # agent is, not from where the generator's state says it sent it.
    reencode: bool = False
    # q(z_t | x_t, x_{t-1}) read from the two frames stacked, by an encoder of its own, instead of
    # from their encodings g. Where frames are carried, the decoder copies what it draws from the
    # previous frame, so nothing makes g hold a small agent's position to a pixel; the move is in
    # the pixels that change between the two frames.
    posterior_frames: bool = False
    # q(z) also reads, for every whole-pixel shift a kernel can make, how well the previous frame
    # shifted by it explains the pixels that changed (motion.shift_costs): a small agent's move
    # is then in q(z)'s input from the first step, where an encoder would have to learn to see it
    # from a decoder that does not yet carry it (docs/pusht.md). With posterior_frames, beside the
    # pair encoder's features; without, in place of the encodings g: q(z) then reads motion only.
    posterior_shifts: bool = False
    # With posterior_shifts: each changed pixel votes for the shift that best explains its 3×3
    # neighbourhood (motion.shift_votes), and q(z) reads the votes, not each shift's mean error over
    # all changed pixels. Off: on PushT z read the move better, the decoders carried it worse.
    shift_votes: bool = False
    # With shift_votes: each changed pixel's vote counts by a weight that q(z) learns from its colour
    # in the two frames (a per-pixel MLP, every weight 1 at first).
    vote_weights: bool = False
    # q(z) also reads how far the centre of each of this many colour kinds moved (motion.kind_moves;
    # without posterior_frames, in place of the encodings g), the colours of what changes in the
    # training frames (motion.colour_kinds) fitted when a run starts, in kind_colours (RGB 0..255): a
    # small agent of its own colour has its move in q(z)'s input to a fraction of a pixel. 0: none.
    colour_kinds: int = 0
    kind_colours: tuple[int, ...] = ()
    # q(z) reads the moves of only this many of the kinds, the most moving (kind_colours' order):
    # an agent moves in nearly every frame, what it pushes only when pushed. 0: every kind.
    posterior_kinds: int = 0
    kind_weights: bool = False  # motion_weight's λ shared equally among the changed pixels' kinds
    # q(z)'s mean starts at its inputs' scale (variance-preserving layers), not PyTorch's default,
    # under which it varies by ~0.007 against a noise of 1, and the decoder learns to ignore it.
    posterior_unit: bool = False
    # λ of the reconstruction's weight on the pixels that change between a target frame and the
    # frame it is predicted from (1 + λ there, 1 elsewhere, normalised to mean 1 so that β_z keeps
    # its meaning in nats). 0: every pixel weighs the same.
    motion_weight: float = 0.0
    # c of an adversarial term beside the reconstruction (model/adversary.py, after SAVP): a patch
    # critic tells predicted next frames from true ones, and the generator is asked to fool it,
    # so that a part whose place is uncertain is not drawn as a haze or left out. 0: off.
    adversarial_weight: float = 0.0
    # Semi-supervised (after LAOM, Nikulin et al. 2025), never called CLASP in a table: c of the
    # term c·‖MLP(z) − u/action_scale‖² on the transitions whose labels training keeps
    # (TrainConfig.labeled_in_training). 0: off, z learned from video alone.
    label_weight: float = 0.0
    forward_weight: float = 0.1  # agrawal: λ of the forward loss
    action_scale: float = 40.0  # labeled models: actions are divided by this (the data's largest |u|)
    action_dim: int = 1  # labeled models: the action's size (the reacher's angle 1, a 2-D move 2)
    factors: int = 256  # width of the multiplicative latent-state interaction (supervised, latent_transform)
    n_cond: int = 5  # K: conditioning frames in training (App. A)
    n_future: int = 10
    random_cond: bool = True  # draw K from 1..n_cond per batch, so one start frame works too

    @property
    def composable(self) -> bool:
        return self.kind == "clasp"

    @property
    def read_kinds(self) -> int:
        """How many colour kinds' moves q(z) reads."""
        return self.posterior_kinds or self.colour_kinds

    @property
    def supervised(self) -> bool:
        return self.kind == "supervised"

    @property
    def transforms(self) -> bool:
        """Whether the latent (the action's embedding, or z) multiplies the generator's output."""
        return self.supervised or (self.latent_transform and self.kind in ("clasp", "baseline"))

    @property
    def forward_inverse(self) -> bool:
        return self.kind == "agrawal"

    @property
    def semi_supervised(self) -> bool:
        """A latent model (CLASP or the baseline) that also reads a few labels while it trains."""
        return self.label_weight > 0 and self.kind in ("clasp", "baseline")

    @property
    def labeled(self) -> bool:
        """Whether the model trains on action labels (the supervised and forward/inverse baselines)."""
        return self.kind in ("supervised", "agrawal")

    @property
    def seq_len(self) -> int:
        return self.n_cond + self.n_future

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        """A configuration from config.json, older layouts included; refuses what it cannot build."""
        d = _upgrade(dict(d))
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown model config keys: {sorted(unknown)}")
        cfg = cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})
        cfg.check()
        return cfg

    def check(self) -> None:
        """Every field of the type and in the range a model can be built from."""
        if self.kind not in MODEL_KINDS:
            raise ValueError(f"kind {self.kind!r} is not one of {', '.join(MODEL_KINDS)}")
        base_size(self.image_size, self.widths)
        if self.output not in OUTPUTS:
            raise ValueError(f"output {self.output!r} is not one of {', '.join(OUTPUTS)}")
        if self.kernel_size % 2 == 0:
            raise ValueError(f"kernel_size must be odd (a kernel centred on its pixel), got {self.kernel_size}")
        if self.rigid_carry and self.output != "carry":
            raise ValueError(f"rigid_carry is how carried frames move: it needs output carry, got {self.output!r}")
        if self.shift_votes and not self.posterior_shifts:
            raise ValueError("shift_votes is what q(z) reads of the shifts: it needs posterior_shifts")
        if self.vote_weights and not self.shift_votes:
            raise ValueError("vote_weights weighs the changed pixels' votes: it needs shift_votes")
        if self.comp_len < 2:
            raise ValueError(f"comp_len must be >= 2 (a composition of at least two latents), got {self.comp_len}")
        for name in ("comp_sum", "comp_latents_only"):
            if getattr(self, name) and self.kind != "clasp":
                raise ValueError(f"{name} is how CLASP composes its latents: the {self.kind} model composes none")
        if self.posterior_kinds > self.colour_kinds:
            raise ValueError(
                f"posterior_kinds reads {self.posterior_kinds} of the colour kinds: there are {self.colour_kinds}"
            )
        if self.kind_weights and not self.colour_kinds:
            raise ValueError("kind_weights shares the motion weight among colour kinds: it needs colour_kinds")
        colours = self.kind_colours
        if colours and (len(colours) != 3 * self.colour_kinds or not all(0 <= c <= 255 for c in colours)):
            raise ValueError(f"kind_colours must be {self.colour_kinds} RGB colours (0..255), got {list(colours)}")
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "kind_colours":
                continue
            if isinstance(v, tuple):
                if not v or not all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in v):
                    raise ValueError(f"{f.name} must be positive integers, got {list(v)}")
            elif isinstance(v, bool) or isinstance(v, str):
                continue
            elif isinstance(v, int) and (v < 0 if f.name in _MAY_BE_ZERO else v <= 0):
                raise ValueError(f"{f.name} must be {'>=' if f.name in _MAY_BE_ZERO else '>'} 0, got {v}")
            elif isinstance(v, float) and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{f.name} must be finite and >= 0, got {v}")


_MAY_BE_ZERO = {"beta_warmup", "comp_frames", "colour_kinds", "posterior_kinds"}  # counts where 0 means "none"


def base_size(image_size: int, widths: tuple[int, ...]) -> int:
    """The side of the encoder's innermost feature map: the image halved once per width, down to 4
    (64 px; 128 px with a fifth width) or 6 (96 px, LeRobot's pusht)."""
    n = len(widths)
    base = image_size // 2**n
    if base not in (4, 6) or base * 2**n != image_size:
        raise ValueError(f"image size {image_size} with {n} widths does not halve down to 4×4 or 6×6 (64, 96, 128 px)")
    return base


def fit_widths(image_size: int, widths: tuple[int, ...]) -> tuple[int, ...]:
    """A preset's widths for a frame larger than they halve down to: a level of half the first width
    in front for each halving more the frame needs (128 px: one), so that the innermost map keeps
    its side and the added full-size layer is the narrowest."""
    while image_size // 2 ** len(widths) > 6 and image_size % 2 ** (len(widths) + 1) == 0:
        widths = (max(1, widths[0] // 2), *widths)
    return widths


# Fields of earlier configs: the experiments whose code is gone (docs/experiments.md), each at the
# value that switched it off. A config that has one switched on cannot be built by this clasp.
_REMOVED = {
    "independence": 0.0,
    "independence_warmup": 0,
    "skip_source": "first",
    "comp_prefix": True,
    "posterior_sigma": 1.0,
    "hard_masks": False,
    "comp_segments": False,
    "posterior_history": False,
    "carry_from_context": False,
    "mask_coherence": 0.0,
    "tolerance": 0,
    "residual_latent": False,
    "coords": False,
    "transport_weight": 0.0,
    "independence_critic": 0.0,
}


def _upgrade(d: dict) -> dict:
    """An earlier config.json layout (three kind booleans, the removed experiments) in this one."""
    if "kind" not in d:
        if d.pop("forward_inverse", False):
            d["kind"] = "agrawal"
        elif d.pop("supervised", False):
            d["kind"] = "supervised"
        else:
            d["kind"] = "clasp" if d.get("composable", True) else "baseline"
        d.pop("composable", None)
        d.pop("supervised", None)
        d.pop("forward_inverse", None)
    if d["kind"] != "clasp":
        d.pop("comp_prefix", None)  # the form of a composition that only CLASP has
    for name, off in _REMOVED.items():
        if name in d and d.pop(name) != off:
            raise ValueError(f"it was trained with {name}, an experiment this clasp no longer has")
    return d


@dataclass
class TrainConfig:
    """How a model is trained."""

    # 3,200 steps, the drop at 2,000: every reacher bar on three seeds in ~16 minutes on 2 cores, where
    # the drop at 3,500 of 4,700 took 23 and 2,800 missed a bar on one seed (docs/benchmarks.md).
    steps: int = 3200
    batch_size: int = 16
    lr: float = 5e-4
    lr_drop_step: int = 2000  # from this step on the learning rate is lr × lr_drop_factor (0: never)
    lr_drop_factor: float = 0.2
    seed: int = 0
    log_every: int = 25
    eval_every: int = 500
    sample_every: int = 2000
    checkpoint_every: int = 250
    grad_clip: float = 100.0
    threads: int = 0  # 0: torch's default, one per core (training is large work)
    # auto: bf16 autocast where the CPU computes bf16 natively (AMX, AVX-512-BF16) or on a GPU, fp32
    # elsewhere; a run's config.json records the precision it resolved to.
    precision: str = "auto"
    channels_last: bool = True  # the convolutions' memory layout: 1.08× a step on AVX2 (docs/benchmarks.md)
    compile: bool = False  # torch.compile the training step (falls back to eager where it cannot)
    labeled: int = 0  # labeled models: train on the first N training sequences only (0: all)
    # semi-supervised: the first N training sequences keep their labels, the others are video only;
    # a quarter of each batch is drawn from the N.
    labeled_in_training: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


# c of the semi-supervised term. A z that says nothing leaves an error of about 0.5 a transition (the
# moves' variance over their scale); carrying a 2-D move to a tenth of its range costs about 4.6 nats of
# KL. At c = 10 (5 against 4.6) PushT's z stayed unused (KL_z 0.01 at step 456); at 100 the labels win.
# Not tuned further (docs/pusht.md).
SEMI_SUPERVISED_WEIGHT = 100.0
PRESETS: dict[str, dict] = {  # sizes and schedules
    "cpu": {"model": {}, "train": {}},  # the defaults, sized for 2 CPU cores (docs/results.md)
    # The appendix's sizes (SVG's DCGAN encoder/decoder, LSTM 2×256), for GPUs.
    "paper": {
        "model": {"widths": (64, 128, 256, 512)},
        "train": {"lr": 2e-4, "steps": 60000, "lr_drop_step": 45000},
    },
    # BAIR on a GPU (App. B: SAVP's generator for BAIR): SAVP's widths (ngf = 32, doubling per level)
    # in our encoder/LSTM/decoder with skips, and the paper's one GPU-day of steps (docs/bair.md).
    "paper-bair": {
        "model": {"widths": (32, 64, 128, 256), "skips": True},
        "train": {"lr": 2e-4, "steps": 200000, "lr_drop_step": 150000},
    },
}
# The objective's weights. clasp: the defaults; paper: the paper's β_z, its composed-latent bit and
# a posterior trained by every step (z then carries the pose here: docs/experiments.md).
OBJECTIVES: dict[str, dict] = {
    "clasp": {},
    "paper": {"beta_z": 1e-2, "comp_indicator": True, "teacher_posterior": False},
}
_TRAIN_FIELDS = {f.name for f in fields(TrainConfig)}
_MODEL_FIELDS = {f.name for f in fields(ModelConfig)}


def build_config(
    preset: str = "cpu", kind: str = "clasp", objective: str = "clasp", **overrides: object
) -> tuple[ModelConfig, TrainConfig]:
    """The model and training configuration of a preset, a model kind and an objective, with
    `overrides` (None values ignored) for any field of either dataclass."""
    for what, value, known in (
        ("preset", preset, PRESETS),
        ("objective", objective, OBJECTIVES),
        ("model", kind, MODEL_KINDS),
    ):
        if value not in known:
            raise ValueError(f"unknown {what} {value!r}: choose one of {', '.join(known)}")
    given = {k: v for k, v in overrides.items() if v is not None}
    if given.get("labeled_in_training"):  # a few labels kept in training: the term that reads them
        given.setdefault("label_weight", SEMI_SUPERVISED_WEIGHT)
    if given.get("precision", "auto") not in PRECISIONS:
        raise ValueError(f"unknown precision {given['precision']!r}: choose one of {', '.join(PRECISIONS)}")
    unknown = set(given) - _TRAIN_FIELDS - _MODEL_FIELDS
    if unknown:
        raise ValueError(f"unknown configuration fields: {sorted(unknown)}")
    p = PRESETS[preset]
    model_fields = {**p["model"], **OBJECTIVES[objective], **{k: v for k, v in given.items() if k in _MODEL_FIELDS}}
    if "image_size" in model_fields and "widths" not in given:
        model_fields["widths"] = fit_widths(model_fields["image_size"], model_fields.get("widths", ModelConfig.widths))
    model = ModelConfig(kind=kind, **model_fields)  # type: ignore[arg-type]
    train = replace(TrainConfig(**p["train"]), **{k: v for k, v in given.items() if k in _TRAIN_FIELDS})
    model.check()
    return model, train
