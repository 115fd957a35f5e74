"""Model and training configuration: plain data, saved into every checkpoint's config.json."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields


@dataclass
class ModelConfig:
    """Everything needed to rebuild a CLASP model, its baseline, or the supervised model."""

    image_size: int = 64
    widths: tuple[int, ...] = (16, 32, 64, 128)  # encoder/decoder channels per resolution
    g_dim: int = 128  # dim of CNN_e(x), paper App. B
    z_dim: int = 10
    lstm_hidden: int = 256
    lstm_layers: int = 2
    infer_hidden: tuple[int, ...] = (256, 128)  # MLP_infer
    comp_hidden: tuple[int, ...] = (32, 32)  # MLP_comp
    composable: bool = True  # False: the Denton & Fergus baseline
    # True: the supervised model after Oh et al. 2015 — no latent and no inference network: the
    # generator is driven by the true action, which also multiplies its output (the action
    # transforms the encoded state). Trained with action labels.
    supervised: bool = False
    # True: the forward/inverse-model baseline after Agrawal et al. 2016 (model/forward_inverse.py),
    # trained with action labels; it has no generator or decoder.
    forward_inverse: bool = False
    forward_weight: float = 0.1  # forward_inverse: λ of the forward loss
    action_scale: float = 40.0  # labeled models: actions are divided by this (the data's largest |u|)
    factors: int = 256  # supervised: width of the multiplicative action-state interaction
    comp_len: int = 4  # C: latents composed into one trajectory latent
    # False: ν composes each window of C latents and is decoded from the window's first frame
    # (the paper). True: ν composes every latent from the first, and each C-th ν is decoded from
    # frame 0 — a rotation code's composition is then a sum over the whole sequence.
    comp_prefix: bool = False
    # The paper appends a bit telling the generator a latent is a composed ν (1) or a z (0).
    # False: ν is read as a z, so a composition must live in the same space as one action.
    comp_indicator: bool = True
    beta_z: float = 1e-2
    beta_nu: float = 1e-8
    # β_z rises linearly from 0 over this many steps (0: constant). Where the decoder must first learn
    # to draw the arm over a texture, a bottleneck at full strength from step 0 leaves z unused
    # (README, varied backgrounds); free early, z gets used, and the full β_z then makes it minimal.
    beta_warmup: int = 0
    # Reconstruction weight 1 + motion_weight·|x_t − x_ref| per pixel (x_ref: the frame the prediction
    # starts from). 0: the paper's plain likelihood. On a textured scene the moving arm is a few
    # percent of the pixels; weighting the pixels that change makes its error, and so z, count.
    motion_weight: float = 0.0
    # Weight of the penalty on how much of z can be predicted from the previous frame alone.
    # An action is independent of the state it is applied in; the next pose is not.
    independence: float = 0.0
    independence_warmup: int = 0  # off for this many steps (z must first be used), then ramped up as long
    # True: the reconstructions of the autoregressive steps (after the conditioning frames) train
    # the generator but send no gradient into q(z): a pose hint in z that corrects the rollout's
    # drift then earns nothing, and z is shaped by the teacher-forced steps and composition only.
    teacher_posterior: bool = False
    skips: bool = False  # decoder skip connections (static backgrounds)
    # Where the skips come from: "first", the first frame (SVG's choice of a conditioning frame), or
    # "median", the pixel-wise median of the conditioning frames: the static scene with the moving arm
    # mostly gone, so the arm itself must come through g and z (README, varied backgrounds).
    skip_source: str = "first"
    n_cond: int = 5  # K: conditioning frames in training (App. A)
    n_future: int = 10
    random_cond: bool = True  # draw K from 1..n_cond per batch, so one start frame works too

    @property
    def labeled(self) -> bool:
        """Whether the model trains on action labels (the supervised and forward/inverse baselines)."""
        return self.supervised or self.forward_inverse

    @property
    def seq_len(self) -> int:
        return self.n_cond + self.n_future

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown model config keys: {sorted(unknown)}")
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**kw)


@dataclass
class TrainConfig:
    """How a model is trained."""

    steps: int = 5000
    batch_size: int = 16
    lr: float = 2e-4
    lr_drop_step: int = 0  # from this step on the learning rate is lr × lr_drop_factor (0: never)
    lr_drop_factor: float = 0.2
    seed: int = 0
    log_every: int = 25
    eval_every: int = 500
    sample_every: int = 2000
    checkpoint_every: int = 250
    grad_clip: float = 100.0
    threads: int = 0  # 0: torch's default
    labeled: int = 0  # labeled models: train on the first N training sequences only (0: all)

    def to_dict(self) -> dict:
        return asdict(self)


# What made z the action on the reacher (README, "What z carries"): a stronger bottleneck than the
# paper's β_z (in our units), composition from the sequence start read as a z, and a posterior
# trained only by teacher-forced steps. The presets differ in sizes only.
_OBJECTIVE = {"beta_z": 1.0, "comp_prefix": True, "comp_indicator": False, "teacher_posterior": True}
PRESETS: dict[str, dict] = {
    # Sized for 2 CPU cores (see README for the measured cost per step).
    "cpu": {
        "model": {"widths": (16, 32, 64, 128), "lstm_hidden": 256, **_OBJECTIVE},
        "train": {"lr": 5e-4, "steps": 4700, "lr_drop_step": 3500},
    },
    # The appendix's sizes (SVG's DCGAN encoder/decoder, LSTM 2×256), for GPUs.
    "paper": {
        "model": {"widths": (64, 128, 256, 512), "lstm_hidden": 256, **_OBJECTIVE},
        "train": {"lr": 2e-4, "steps": 60000, "lr_drop_step": 45000},
    },
    # BAIR on a GPU (App. B: SAVP's generator for BAIR): SAVP's widths (ngf = 32, doubling per level)
    # in our encoder/LSTM/decoder with skips, and the paper's one GPU-day of steps (README, BAIR).
    "paper-bair": {
        "model": {"widths": (32, 64, 128, 256), "lstm_hidden": 256, "skips": True, **_OBJECTIVE},
        "train": {"lr": 2e-4, "steps": 200000, "lr_drop_step": 150000},
    },
}


def preset(name: str) -> tuple[ModelConfig, TrainConfig]:
    """The model and training configuration of a named preset."""
    p = PRESETS[name]
    return ModelConfig(**p["model"]), TrainConfig(**p["train"])
