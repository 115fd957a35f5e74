"""The model settings a new run takes from the kind of its data: what was measured to work on
video clasp drew itself (the defaults of ModelConfig) and on video it did not (docs/pusht.md)."""

from __future__ import annotations

from clasp_cli.model.config import ModelConfig

# What the decoder copies through skips: a static textured scene (the paper's choice, App. B), and
# any video clasp did not draw.
TEXTURED = ("backgrounds", "bair", "lerobot", "videos")
# Video clasp did not draw, whose agent may be small in the frame (PushT's disc is 12 of 4,096
# pixels, cheaper to leave out than to draw): frames are predicted by carrying the previous one's
# pixels, and the pixels that change weigh 1 + λ (docs/pusht.md).
UNDRAWN = ("bair", "lerobot", "videos")
UNDRAWN_MOTION_WEIGHT = 10.0
UNDRAWN_BETA_WARMUP = 600  # steps: see ModelConfig.beta_warmup
UNDRAWN_COMP_LEN, UNDRAWN_COMP_FRAMES = 2, 1  # ModelConfig.comp_frames
UNDRAWN_KL_FREE = 12.0  # nats a transition: room for a move and what it pushes (PushT's z used all of 6)
UNDRAWN_SAMPLE_NOISE = 0.25  # ModelConfig.sample_noise: PushT's latent models 0.90–1.06 px, 1.05–1.12 at 1
UNDRAWN_COLOUR_KINDS = 8  # ModelConfig.colour_kinds: PushT's agent is one kind at 6 and 8, three at 12


def data_defaults(model_cfg: ModelConfig, variant: str) -> dict:
    """The model fields a new run takes from its data's kind: decoder skips for textured scenes; for
    video clasp did not draw, carried frames whose masks are rounded when predicting and motion
    weights, one composed frame that weighs as one predicted frame, and for its latent models (CLASP
    and the baseline) the latent settings measured on PushT (docs/pusht.md): a posterior that reads
    the shift costs and the moves of UNDRAWN_COLOUR_KINDS colour kinds, among which the motion
    weight is shared, starts at its inputs' scale and multiplies the generator's output; a
    bottleneck that opens over UNDRAWN_BETA_WARMUP steps above UNDRAWN_KL_FREE free nats, and a
    generator that trains on samples of q(z) narrowed to UNDRAWN_SAMPLE_NOISE."""
    undrawn = variant in UNDRAWN
    latent = undrawn and not model_cfg.labeled
    return {
        "skips": model_cfg.skips or variant in TEXTURED,
        "output": "carry" if undrawn else model_cfg.output,
        "round_masks": undrawn or model_cfg.round_masks,
        "rigid_carry": model_cfg.rigid_carry,
        "reencode": model_cfg.reencode,
        "motion_weight": UNDRAWN_MOTION_WEIGHT if undrawn else model_cfg.motion_weight,
        "posterior_frames": model_cfg.posterior_frames,
        "posterior_shifts": latent or model_cfg.posterior_shifts,
        "shift_votes": model_cfg.shift_votes,
        "vote_weights": model_cfg.vote_weights,
        "posterior_unit": latent or model_cfg.posterior_unit,
        "latent_transform": latent or model_cfg.latent_transform,
        "beta_warmup": UNDRAWN_BETA_WARMUP if latent else model_cfg.beta_warmup,
        "kl_free": UNDRAWN_KL_FREE if latent else model_cfg.kl_free,
        "sample_noise": UNDRAWN_SAMPLE_NOISE if latent else model_cfg.sample_noise,
        # a small agent's move weighs as much as that of what it pushes (docs/pusht.md)
        "colour_kinds": UNDRAWN_COLOUR_KINDS if latent else model_cfg.colour_kinds,
        "kind_weights": latent or model_cfg.kind_weights,
        "posterior_kinds": model_cfg.posterior_kinds,
        # the move of a small agent is a few pixels of a frame: q(z) needs every step's error
        "teacher_posterior": model_cfg.teacher_posterior and not undrawn,
        # one composition, of two moves: a carry reaches 8 px, PushT's agent moves 11 px in four frames
        "comp_len": UNDRAWN_COMP_LEN if undrawn else model_cfg.comp_len,
        "comp_frames": UNDRAWN_COMP_FRAMES if undrawn else model_cfg.comp_frames,
        # and that composed frame weighs as one predicted frame: as all fourteen, it taught the
        # carrying decoder to erase the agent (docs/pusht.md)
        "comp_per_frame": undrawn or model_cfg.comp_per_frame,
    }
