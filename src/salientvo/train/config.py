"""Training recipes: each stage's settings as frozen dataclasses.

A recipe holds the network architecture and the settings of the three stages of the paper
(§III-B, §III-D, §III-E, §IV-A): homography pre-training (a feature sub-stage, then a flow
sub-stage), pose-only training and salient patch refining. ``paper`` has the paper's
numbers (and what it inherits from DPVO); ``small`` and ``micro`` are derived from it with
:func:`dataclasses.replace` (never copied), for 2 CPU cores and for tests.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace

from salientvo.data.homography import HomographyConfig
from salientvo.nn.config import CPU_NETWORK, PAPER_NETWORK, NetworkConfig
from salientvo.optim.ba import TRAINING_BA_CONFIG, BAConfig
from salientvo.vo.config import CPU_PRESET, PAPER_PRESET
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


#: the flow pre-training's choices of what trains the confidence (see
#: :attr:`HomographyStageConfig.confidence_target`)
CONFIDENCE_TARGETS = ("nll", "landed")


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
    #: "feature": L_F only, trains the matching encoder; "flow": eq. 8, trains everything
    sub_stage: str = "feature"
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
    #: (docs/benchmarks.md, eleventh session)
    far_fraction: float = 0.0
    far_displacement_px: tuple[float, float] = (8.0, 24.0)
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
    confidence_target: str = "nll"
    landed_px: float = 1.0
    #: γ of the feature loss (logits are γ · cosine similarity)
    temperature: float = 10.0
    weight_salient: float = 1.0
    weight_random: float = 0.2
    weight_flow: float = 0.4

    def __post_init__(self) -> None:
        if self.sub_stage not in ("feature", "flow"):
            raise ValueError(f"sub_stage must be 'feature' or 'flow', got {self.sub_stage!r}")
        if self.confidence_target not in CONFIDENCE_TARGETS:
            raise ValueError(
                f"confidence_target must be one of {CONFIDENCE_TARGETS}, "
                f"got {self.confidence_target!r}"
            )
        if self.landed_px <= 0:
            raise ValueError("landed_px must be positive")
        if not 0 <= self.far_fraction <= 1:
            raise ValueError("far_fraction must be in [0, 1]")
        low, high = self.far_displacement_px
        if not 0 < low <= high:
            raise ValueError("far_displacement_px must be a range (low, high), 0 < low <= high")


@dataclass(frozen=True)
class PerturbedStart:
    """The unroll's poses start at the ground truth disturbed by random noise, instead of
    DPVO's identity (see :func:`salientvo.train.unroll.perturbed_start`).

    From the identity every edge starts at its whole motion, which the context and the
    clip's other edges predict (a motion prior): pose-only training then learns that prior
    and stops correcting flow (docs/benchmarks.md, tenth session). A random disturbance of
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

    def __post_init__(self) -> None:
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
        if self.stage.sub_stage != "flow":
            raise ValueError("the photo flow term uses a flow sub-stage's settings")
        if self.weight <= 0:
            raise ValueError("the photo flow weight must be positive")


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

    def __post_init__(self) -> None:
        if not 2 <= self.init_frames <= self.clip.frames:
            raise ValueError("need 2 <= init_frames <= clip frames")
        check_damping(self.translation_damping, self.rotation_damping)
        if self.num_salient + self.num_random < 1:
            raise ValueError("a clip needs patches")
        if self.patch_lifetime < 1:
            raise ValueError("patch_lifetime must be positive")


@dataclass(frozen=True)
class Recipe:
    name: str
    network: NetworkConfig
    feature: HomographyStageConfig
    flow: HomographyStageConfig
    pose: PoseStageConfig
    refine: PoseStageConfig

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, sort_keys=True, default=str)


def _paper() -> Recipe:
    feature = HomographyStageConfig(optim=OptimConfig(steps=100_000, lr=1e-4, batch_size=16))
    flow = replace(
        feature, sub_stage="flow", optim=OptimConfig(steps=20_000, lr=5e-5, batch_size=4)
    )
    pose = PoseStageConfig(optim=OptimConfig(steps=240_000, lr=8e-5))
    refine = replace(
        pose,
        optim=OptimConfig(steps=60_000, lr=2e-6),
        clip=replace(pose.clip, max_pose_distance=8.0),
        num_salient=60,
        num_random=20,
    )
    return Recipe("paper", PAPER_NETWORK, feature, flow, pose, refine)


PAPER_RECIPE = _paper()


def _small() -> Recipe:
    """The shipped CPU model: the CPU network at 320×240, shorter clips, fewer patches."""
    p = PAPER_RECIPE
    homography = replace(p.feature.homography, height=192, width=256, frames=4)
    feature = replace(
        p.feature,
        optim=replace(p.feature.optim, steps=1500, batch_size=2, lr=3e-4, checkpoint_every=100),
        homography=homography,
        num_salient=48,
        num_random=16,
        nms_radius=1,
    )
    flow = replace(
        p.flow,
        optim=replace(p.flow.optim, steps=600, batch_size=1, lr=2e-4, checkpoint_every=50),
        homography=homography,
        num_salient=48,
        num_random=16,
        nms_radius=1,
        iterations=6,
    )
    clip = replace(p.pose.clip, frames=8, height=240, width=320)
    pose = replace(
        p.pose,
        optim=replace(p.pose.optim, steps=2400, lr=2e-4, checkpoint_every=50),
        clip=clip,
        updates=10,
        init_frames=5,
        # From the first update: its δ (identity poses, fresh hidden state) is what the
        # odometry's static-start probe reads; unsupervised, it shrank within 150 steps.
        loss_from_update=0,
        num_random=32,
        nms_radius=1,
        patch_lifetime=CPU_PRESET.patch_lifetime,
        scale_switch=ScaleSwitchConfig(window=150, min_relative_decrease=0.05, max_fraction=0.5),
        validate_every=200,
        validation_frames=40,
    )
    refine = replace(
        pose,
        optim=replace(pose.optim, steps=200, lr=2e-5),
        clip=replace(clip, max_pose_distance=p.refine.clip.max_pose_distance),
        num_salient=24,
        num_random=8,
    )
    return Recipe("small", CPU_NETWORK, feature, flow, pose, refine)


SMALL_RECIPE = _small()


def _small_extend() -> Recipe:
    """A second `small` pose stage, started from a finished one (``--init``) on a larger
    set of sequences: half the peak learning rate, half the steps. Its other stages are
    `small`'s."""
    s = SMALL_RECIPE
    pose = replace(
        s.pose,
        optim=replace(s.pose.optim, steps=s.pose.optim.steps // 2, lr=s.pose.optim.lr / 2),
    )
    return replace(s, name="small-extend", pose=pose)


SMALL_EXTEND_RECIPE = _small_extend()


def _small_prior() -> Recipe:
    """`small-extend` with the unroll's new frames started at the CPU odometry preset's
    motion-model prediction (its damping factors) instead of the previous pose: training
    sees the initial errors the odometry has at inference. Refining likewise."""
    s = SMALL_EXTEND_RECIPE
    prior = {
        "translation_damping": CPU_PRESET.translation_damping,
        "rotation_damping": CPU_PRESET.rotation_damping,
    }
    pose, refine = replace(s.pose, **prior), replace(s.refine, **prior)
    return replace(s, name="small-prior", pose=pose, refine=refine)


SMALL_PRIOR_RECIPE = _small_prior()


def _small_photoflow() -> Recipe:
    """`small` with five times the flow pre-training (3,000 steps: it was still improving
    at 600), half the pose steps, and the flow term on photos kept in the pose and refining
    stages (:class:`PhotoFlowConfig`), so that pose training on rendered sequences does not
    undo what the photos taught."""
    s = SMALL_RECIPE
    flow = replace(s.flow, optim=replace(s.flow.optim, steps=5 * s.flow.optim.steps))
    photo_flow = PhotoFlowConfig(stage=flow, weight=1.0)
    # Half `small`'s pose steps: it starts from a better flow, and pose training on the
    # rendered sequences is what drifts from the real photos.
    pose_optim = replace(s.pose.optim, steps=s.pose.optim.steps // 2)
    pose = replace(s.pose, optim=pose_optim, photo_flow=photo_flow)
    refine = replace(s.refine, photo_flow=photo_flow)
    return replace(s, name="small-photoflow", flow=flow, pose=pose, refine=refine)


SMALL_PHOTOFLOW_RECIPE = _small_photoflow()

#: clip frames within this many of the sequence's mean steps of each other: in practice the
#: next frame or the one after it (see :func:`_small_near`)
NEAR_CLIP_POSE_DISTANCE = 1.0


def _small_near() -> Recipe:
    """`small` with clips of nearby frames in pose training and refining.

    The renderer's sequences turn 2-7 degrees a frame (median per sequence; TartanAir's
    hospital about 1), so clips whose frames are up to 8.5 mean steps apart (the paper's
    setting, on TartanAir) put most of their edges beyond the correlation's reach: at
    320×240 the median true flow between consecutive clip frames is 7 feature pixels and
    21 between the other pairs of a clip, against 2.7 and 9 with this recipe. The pose loss
    cannot be lowered through flow the network cannot see, and in the first 100 steps the
    network learns to predict δ ≈ 0 instead (`salientvo.eval.flow`, docs/benchmarks.md).
    """
    s = SMALL_RECIPE
    pose_clip = replace(s.pose.clip, max_pose_distance=NEAR_CLIP_POSE_DISTANCE)
    refine_clip = replace(s.refine.clip, max_pose_distance=NEAR_CLIP_POSE_DISTANCE)
    pose = replace(s.pose, clip=pose_clip)
    refine = replace(s.refine, clip=refine_clip)
    return replace(s, name="small-near", pose=pose, refine=refine)


SMALL_NEAR_RECIPE = _small_near()

#: pose steps of `small-disturbed`: what one session of 2 CPU cores fits (about 3.4 s a
#: step from the disturbed start)
DISTURBED_POSE_STEPS = 900
DISTURBED_REFINE_STEPS = 100


def _small_disturbed() -> Recipe:
    """`small` with the unroll's poses started at the disturbed ground truth
    (:class:`PerturbedStart`) in pose training and refining, and shorter stages.

    From `small`'s identity start, 100 pose steps erase the flow pre-training taught (a
    4-pixel displacement is left at 4.9 pixels after 8 updates, against 0.31 before): the
    network learns the clip's motion from its context and edges, which that start makes
    predictable, and the scale alignment rewards a tiny motion in the right direction.
    From the disturbed start the error each update must remove is random; after 200 steps
    the same displacement ends at 0.57 pixels (docs/benchmarks.md, tenth session).
    """
    s = SMALL_RECIPE
    start = PerturbedStart()
    pose = replace(s.pose, start=start, optim=replace(s.pose.optim, steps=DISTURBED_POSE_STEPS))
    refine = replace(
        s.refine, start=start, optim=replace(s.refine.optim, steps=DISTURBED_REFINE_STEPS)
    )
    return replace(s, name="small-disturbed", pose=pose, refine=refine)


SMALL_DISTURBED_RECIPE = _small_disturbed()

#: share of the flow pre-training's edges that `small-calibrated` starts beyond reach: in
#: the odometry about half of the edges are 4 pixels or more off (docs/benchmarks.md)
CALIBRATED_FAR_FRACTION = 0.5


def _small_calibrated() -> Recipe:
    """`small-disturbed` with half of the flow pre-training's edges started beyond the
    correlation's reach (:attr:`HomographyStageConfig.far_fraction`), so that the
    confidence learns to reject what δ cannot correct.

    With a perfect judge of its δ (confidence zeroed where δ misses the truth by more than
    a pixel) the flow pre-training's network beats the shipped model in the odometry on
    4 of 6 tuning sequences; with its own confidence it is 2.4 times worse: most of the
    odometry's edges start 8 pixels or more off, and there it keeps a third of full
    confidence (docs/benchmarks.md, eleventh session)."""
    s = SMALL_DISTURBED_RECIPE
    flow = replace(s.flow, far_fraction=CALIBRATED_FAR_FRACTION)
    return replace(s, name="small-calibrated", flow=flow)


SMALL_CALIBRATED_RECIPE = _small_calibrated()


def _micro() -> Recipe:
    """Minutes per stage on a CPU: for tests and the ablation."""
    s = SMALL_RECIPE
    network = replace(s.network, feature_dim=32, context_dim=64, encoder_width=8)
    homography = replace(s.feature.homography, height=96, width=128, frames=3)
    feature = replace(
        s.feature,
        optim=replace(s.feature.optim, steps=40, checkpoint_every=10),
        homography=homography,
        num_salient=16,
        num_random=8,
    )
    flow = replace(
        s.flow,
        optim=replace(s.flow.optim, steps=20, batch_size=2, checkpoint_every=10),
        homography=homography,
        num_salient=16,
        num_random=8,
        iterations=3,
    )
    clip = replace(s.pose.clip, frames=6, height=96, width=128)
    pose = replace(
        s.pose,
        optim=replace(s.pose.optim, steps=20, batch_size=2, checkpoint_every=5),
        clip=clip,
        updates=6,
        init_frames=4,
        num_random=16,
        scale_switch=ScaleSwitchConfig(window=5, min_relative_decrease=0.05, max_fraction=0.5),
        validate_every=10,
        validation_frames=12,
    )
    refine = replace(
        pose,
        optim=replace(pose.optim, steps=10),
        clip=replace(clip, max_pose_distance=s.refine.clip.max_pose_distance),
        num_salient=12,
        num_random=4,
    )
    return Recipe("micro", network, feature, flow, pose, refine)


MICRO_RECIPE = _micro()


def with_seed(recipe: Recipe, seed: int) -> Recipe:
    """The recipe with every stage's training seed (sample order, patches, augmentation and
    a random network's initialisation) set to ``seed``."""

    def seeded(stage):
        return replace(stage, optim=replace(stage.optim, seed=seed))

    return replace(
        recipe,
        feature=seeded(recipe.feature),
        flow=seeded(recipe.flow),
        pose=seeded(recipe.pose),
        refine=seeded(recipe.refine),
    )


RECIPES: dict[str, Recipe] = {
    r.name: r
    for r in (
        PAPER_RECIPE,
        SMALL_RECIPE,
        SMALL_EXTEND_RECIPE,
        SMALL_PRIOR_RECIPE,
        SMALL_PHOTOFLOW_RECIPE,
        SMALL_NEAR_RECIPE,
        SMALL_DISTURBED_RECIPE,
        SMALL_CALIBRATED_RECIPE,
        MICRO_RECIPE,
    )
}
