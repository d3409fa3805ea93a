"""The settings of the training stages, as frozen dataclasses (the recipes' schema).

Each stage of the paper (§III-B, §III-D, §III-E, §IV-A) has its settings class: homography
pre-training (:class:`HomographyStageConfig`, a feature sub-stage, then a flow sub-stage),
pose-only training and salient patch refining (:class:`PoseStageConfig`). The recipes that
fill them in are in :mod:`salientvo.train.recipes`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from salientvo.data.homography import HomographyConfig
from salientvo.optim.ba import TRAINING_BA_CONFIG, BAConfig
from salientvo.train.losses import PoseLossForm
from salientvo.vo.config import PAPER_PRESET
from salientvo.vo.motion import check_damping


@dataclass(frozen=True)
class OptimConfig:
    """AdamW with a one-cycle schedule (DPVO's: 1 % warm-up, linear anneal), clipped."""

    steps: int
    lr: float
    batch_size: int = 1
    weight_decay: float = 1e-6
    warmup_fraction: float = 0.01
    grad_clip_norm: float = 10.0
    #: a checkpoint (model, optimizer, scheduler, state) every this many steps
    checkpoint_every: int = 500
    seed: int = 0

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_size < 1 or self.lr <= 0:
            raise ValueError("steps, batch_size and lr must be positive")
        if not 0 < self.warmup_fraction < 1:
            raise ValueError("warmup_fraction must be in (0, 1)")


@dataclass(frozen=True)
class AugmentConfig:
    """Photometric augmentation of training clips (DPVO's colour jitter and greyscale)."""

    brightness: float = 0.25
    contrast: float = 0.25
    saturation: float = 0.25
    hue_deg: float = 7.0
    grayscale_probability: float = 0.1


class SubStage(StrEnum):
    #: L_F only: trains the matching encoder
    FEATURE = "feature"
    #: eq. 8: trains everything
    FLOW = "flow"


class DeltaLoss(StrEnum):
    """What trains the flow pre-training's δ (see :attr:`HomographyStageConfig.delta_loss`)."""

    NLL = "nll"
    NORM = "norm"


class ConfidenceTarget(StrEnum):
    """What trains the flow pre-training's confidence (see
    :attr:`HomographyStageConfig.confidence_target`)."""

    NLL = "nll"
    LANDED = "landed"


def _check_choice(config: object, name: str, choices: type[StrEnum]) -> None:
    """ValueError unless the field is one of the enum's values (stored as the enum)."""
    value = getattr(config, name)
    try:
        object.__setattr__(config, name, choices(value))
    except ValueError:
        allowed = ", ".join(repr(c.value) for c in choices)
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}") from None


@dataclass(frozen=True)
class HomographyStageConfig:
    """Homography pre-training (paper §III-B): one sub-stage (feature or flow).

    Unroll of one sample of ``homography.frames`` frames: every frame selects
    ``num_salient`` salient + ``num_random`` random patches; edges join each patch to every
    other frame (all ordered pairs i ≠ j). The patch starts at its true position in the
    target frame plus a random displacement, uniform in ±``max_displacement`` feature
    pixels per axis (inside the coarse correlation level's reach of ±corr_radius·4), and
    moves by the predicted δ in each of ``iterations`` updates (no BA: there is no 3D).
    """

    optim: OptimConfig
    sub_stage: SubStage = SubStage.FEATURE
    homography: HomographyConfig = field(default_factory=HomographyConfig)
    num_salient: int = 96
    num_random: int = 32
    nms_radius: int = 4
    iterations: int = 8
    max_displacement: float = 4.0
    #: this share of the edges instead starts beyond the correlation's reach, displaced by
    #: a length uniform in ``far_displacement_px`` (feature pixels) in a random direction.
    #: δ cannot correct them, so the flow NLL teaches the confidence to go to zero there
    #: (its optimum is Σ = 1/e²): in the odometry most edges start that far off, and a
    #: network trained only within reach still gives them a third of full confidence
    #: (docs/experiments/confidence-calibration.md)
    far_fraction: float = 0.0
    far_displacement_px: tuple[float, float] = (8.0, 24.0)
    #: this share of the edges (of those not far) instead starts near its truth, uniform in
    #: ±``near_displacement_px`` per axis: in the odometry the edges into a new frame start
    #: at the motion model's guess, most of them a fraction of a pixel off their line, with
    #: no hidden state yet, and δ must leave them there (docs/experiments/
    #: oriented-confidence.md: the network's first δ moved them farther off on real video)
    near_fraction: float = 0.0
    near_displacement_px: float = 1.0
    #: edges whose point is hidden in the target frame (occluded or outside it) train the
    #: confidence too: their NLL with δ detached (the homography still says where the
    #: point is), so that the confidence learns to fall where the point cannot be seen
    hidden_confidence: bool = False
    #: what trains the confidence. "nll": the flow NLL itself (eq. 7; its optimum is
    #: Σ = min(1, 1/e²), over edges the network cannot tell apart 1/mean(e²), which a few
    #: far edges pull down for all). "landed": a binary cross-entropy of each axis'
    #: confidence against whether this update's δ lands within ``landed_px`` of the truth
    #: (its optimum is the probability of landing), δ still trained by the NLL's weighted
    #: squared error with the confidence held fixed
    confidence_target: ConfidenceTarget = ConfidenceTarget.NLL
    landed_px: float = 1.0
    #: what trains δ. "nll": eq. 7's weighted squared error (with a confidence below 1 its
    #: gradient, 2 w e, vanishes as the error e does: edges a fraction of a pixel off teach
    #: δ almost nothing). "norm": the Euclidean length of the error (DPVO's flow loss; a
    #: gradient of unit length at any error, so sub-pixel errors weigh as much as large
    #: ones), the confidence then trained by its own target with δ held fixed
    delta_loss: DeltaLoss = DeltaLoss.NLL
    #: iteration k of the K weighs iteration_gamma^(K-1-k), the weights scaled to a mean
    #: of 1: below 1 the later iterations weigh more (RAFT's sequence loss uses 0.8), so
    #: that δ is taught to stay where the first updates brought it (the error from a true
    #: start dips to 0.11 px at the third update and rises to 0.13 by the eighth:
    #: docs/experiments/homography-floor.md); 1: every iteration alike (eq. 8's mean)
    iteration_gamma: float = 1.0
    #: γ of the feature loss (logits are γ · cosine similarity)
    temperature: float = 10.0
    weight_salient: float = 1.0
    weight_random: float = 0.2
    weight_flow: float = 0.4

    def __post_init__(self) -> None:
        _check_choice(self, "sub_stage", SubStage)
        _check_choice(self, "confidence_target", ConfidenceTarget)
        _check_choice(self, "delta_loss", DeltaLoss)
        if self.landed_px <= 0:
            raise ValueError("landed_px must be positive")
        if not 0 <= self.far_fraction <= 1:
            raise ValueError("far_fraction must be in [0, 1]")
        low, high = self.far_displacement_px
        if not 0 < low <= high:
            raise ValueError("far_displacement_px must be a range (low, high), 0 < low <= high")
        if not 0 <= self.near_fraction <= 1 or self.near_displacement_px <= 0:
            raise ValueError("need near_fraction in [0, 1] and near_displacement_px > 0")
        if not 0 < self.iteration_gamma <= 1:
            raise ValueError("iteration_gamma must be in (0, 1]")


@dataclass(frozen=True)
class PerturbedStart:
    """The unroll's poses start at the ground truth disturbed by random noise, instead of
    DPVO's identity (see :func:`salientvo.train.unroll.perturbed_start`).

    From the identity every edge starts at its whole motion, which the context and the
    clip's other edges predict (a motion prior): pose-only training then learns that prior
    and stops correcting flow (docs/experiments/disturbed-start.md). A random disturbance of
    each frame cannot be predicted from anything but the correlation. The start uses the
    poses only (the training label), no depth.
    """

    #: per-axis standard deviation of each frame's rotation disturbance (frame 0: none)
    rotation_noise_deg: float = 2.0
    #: per-axis standard deviation of its translation disturbance, in mean steps
    translation_noise_steps: float = 0.5
    #: the start translations are in units in which one mean step gives this parallax
    #: (feature pixels) at the mean random initial inverse depth
    step_parallax_px: float = 2.0
    #: a frame the unroll adds starts at the motion model's prediction from the current
    #: estimate (the stage's damping factors), as in the odometry, instead of keeping its
    #: disturbed start: its edges from converged patches then start near the truth, which
    #: the odometry's fresh edges mostly do and the disturbed start never shows
    added_frames_from_motion_model: bool = False
    #: each clip's noise is multiplied by a factor drawn uniformly from this range: with a
    #: lower end below 1 some clips start near the truth, so the network also sees fresh
    #: edges that are already right (most of the odometry's), which it should leave alone
    noise_scale: tuple[float, float] = (1.0, 1.0)
    #: this share of the clips starts at DPVO's identity instead (poses, and added frames
    #: at the motion model), so that the network also sees the odometry's own start
    identity_share: float = 0.0

    def __post_init__(self) -> None:
        if not 0 <= self.identity_share <= 1:
            raise ValueError("identity_share must be in [0, 1]")
        if self.rotation_noise_deg < 0 or self.translation_noise_steps < 0:
            raise ValueError("noise levels must be non-negative")
        low, high = self.noise_scale
        if not 0 <= low <= high:
            raise ValueError("noise_scale must be a range (low, high) with 0 <= low <= high")
        if self.step_parallax_px <= 0:
            raise ValueError("step_parallax_px must be positive")


@dataclass(frozen=True)
class ScaleSwitchConfig:
    """When the pose loss switches from translation normalisation to Umeyama scale.

    The loss is averaged over blocks of ``window`` steps; once a block's mean is less than
    ``min_relative_decrease`` below the previous block's ("not rapidly decreasing"), or at
    ``max_fraction`` of the stage at the latest, the Umeyama alignment takes over.
    """

    window: int = 2000
    min_relative_decrease: float = 0.05
    max_fraction: float = 0.5


@dataclass(frozen=True)
class ClipConfig:
    """Clip selection from poses alone (no depth): "pairs within 0–8.5 average poses".

    The pose distance of frames a and b is ``max(‖t_a − t_b‖ / τ, ∠(R_a, R_b) / ρ)`` with τ,
    ρ the sequence's mean translation and rotation between consecutive frames. A clip starts
    at a random frame; each next frame is drawn uniformly from the following frames within
    ``max_pose_distance`` of the current one (the very next frame is always allowed).
    """

    frames: int = 15
    max_pose_distance: float = 8.5
    height: int = 480
    width: int = 640


@dataclass(frozen=True)
class PhotoFlowConfig:
    """A homography flow term kept in pose-only training (not in the paper: label-free).

    Each step adds ``weight`` × the flow pre-training loss (eq. 8) of one homography sample
    of the photos (``stage``'s settings) to the pose loss, so that the flow learnt on real
    photos is not unlearnt on rendered sequences.
    """

    stage: HomographyStageConfig
    weight: float = 1.0

    def __post_init__(self) -> None:
        if self.stage.sub_stage is not SubStage.FLOW:
            raise ValueError("the photo flow term uses a flow sub-stage's settings")
        if self.weight <= 0:
            raise ValueError("the photo flow weight must be positive")


@dataclass(frozen=True)
class PoseLossConfig:
    """The pose stages' loss: eq. 10, and the label-free terms added to it (see
    :mod:`salientvo.train.losses`). The defaults are the paper's loss alone."""

    #: the estimate's scale factor inside the autograd graph (a closed form) instead of a
    #: detached constant
    differentiable_scale: bool = False
    form: PoseLossForm = PoseLossForm.JOINT
    #: weight of the epipolar term (mean Sampson distance of the edges' targets to their
    #: epipolar lines under the true poses, feature pixels) on every update the pose loss
    #: counts; 0: none
    epipolar_weight: float = 0.0
    #: frame pairs closer than this many mean steps have no epipolar line: left out
    epipolar_min_baseline_steps: float = 0.05
    #: a target's distance counts up to this (feature pixels; beyond it, no gradient)
    epipolar_max_px: float = 16.0
    #: weight of the consistency term (mean distance of the edges' targets to their
    #: reprojections at the true poses with the inverse depths the targets imply, feature
    #: pixels; pairs and cap as the epipolar term's) on every update the pose loss counts;
    #: 0: none
    consistency_weight: float = 0.0
    #: Gauss-Newton steps of the consistency term's depth-only BA
    consistency_iterations: int = 4

    def __post_init__(self) -> None:
        _check_choice(self, "form", PoseLossForm)
        if self.epipolar_weight < 0 or self.epipolar_min_baseline_steps < 0:
            raise ValueError("epipolar_weight and epipolar_min_baseline_steps must be >= 0")
        if self.epipolar_max_px <= 0:
            raise ValueError("epipolar_max_px must be positive")
        if self.consistency_weight < 0 or self.consistency_iterations < 1:
            raise ValueError("need consistency_weight >= 0 and consistency_iterations >= 1")


class Encoder(StrEnum):
    MATCHING = "matching"
    CONTEXT = "context"


@dataclass(frozen=True)
class PoseStageConfig:
    """Pose-only training (paper §III-D) and salient refining (§III-E): the odometry
    unrolled over a clip, DPVO's schedule (8 frames, then one more per update)."""

    optim: OptimConfig
    clip: ClipConfig = field(default_factory=ClipConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    updates: int = 18
    init_frames: int = 8
    #: the pose loss counts from this update on (0-based; DPVO: the 3rd)
    loss_from_update: int = 2
    #: patches: ``num_salient`` drawn from the salient pool (eq. 11) + ``num_random`` random
    num_salient: int = 0
    num_random: int = 80
    nms_radius: int = 4
    #: a patch is linked to the frames within this many frames of its own, as in the
    #: odometry (:attr:`salientvo.vo.config.VOConfig.patch_lifetime`)
    patch_lifetime: int = PAPER_PRESET.patch_lifetime
    ba: BAConfig = TRAINING_BA_CONFIG
    scale_switch: ScaleSwitchConfig = field(default_factory=ScaleSwitchConfig)
    #: the estimate's scale factor is clamped to this; it only guards against an estimate
    #: that does not move (DPVO's 10 applies to scenes it normalised by their true depth;
    #: here the estimate starts in units of its random initial depths)
    max_scale: float = 100.0
    #: held-out sequences and how often their ATE is measured (0: never)
    validate_every: int = 5000
    validation_frames: int = 60
    #: a frame added during the unroll starts at the odometry's motion-model prediction
    #: with these damping factors (:func:`salientvo.vo.motion.predict_pose`); 0 / 0 starts
    #: it at the previous frame's pose, as DPVO's training does
    translation_damping: float = 0.0
    rotation_damping: float = 0.0
    #: the homography flow term on photos (None: the paper's pose loss alone)
    photo_flow: PhotoFlowConfig | None = None
    #: poses start at the disturbed ground truth (None: at the identity, new frames at the
    #: previous pose or the motion model, as DPVO)
    start: PerturbedStart | None = None
    loss: PoseLossConfig = field(default_factory=PoseLossConfig)
    #: the gradient reaching the δ head's output and the Σ head's logits is clamped to
    #: ±this per element (DPVO's 0.01); None: not clamped
    head_grad_clip: float | None = None
    #: encoders kept as the start weights left them (not trained, run without gradient)
    frozen_encoders: tuple[Encoder, ...] = ()
    #: the updates before ``loss_from_update`` run without gradient (the loss does not see
    #: them: only the hidden state they leave carries over), which saves their backward
    no_grad_before_loss: bool = False
    #: train the confidence head (Σ) alone: the encoders, the update operator's trunk and
    #: the δ head stay as the start weights left them and run without gradient
    confidence_only: bool = False

    def __post_init__(self) -> None:
        if self.confidence_only and self.photo_flow is not None:
            raise ValueError("the photo flow term trains δ: it has no place in confidence_only")
        if not 2 <= self.init_frames <= self.clip.frames:
            raise ValueError("need 2 <= init_frames <= clip frames")
        check_damping(self.translation_damping, self.rotation_damping)
        if self.num_salient + self.num_random < 1:
            raise ValueError("a clip needs patches")
        if self.patch_lifetime < 1:
            raise ValueError("patch_lifetime must be positive")
        if self.head_grad_clip is not None and self.head_grad_clip <= 0:
            raise ValueError("head_grad_clip must be positive (or None)")
        object.__setattr__(self, "frozen_encoders", tuple(Encoder(e) for e in self.frozen_encoders))
