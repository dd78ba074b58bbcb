"""What a distillation run is asked (:class:`DistillRequest`, the ``python -m training.distill``
options as keywords), the envs it makes (the student's, the teacher's, the head-only episodes'),
what it produced (:class:`DistillResult`) and the checks done before any env starts."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from envs.arguments import check_robot_flags, robot_kwargs
from envs.pour_env import CAMERAS, FIRST_IMAGE
from outputs import OutputPathError, argtypes, check_output_path
from training import POUR_ENV_ID
from training.env_spec import EnvSpec
from training.image_policy import ANCHORS
from training.policy_io import read_meta, sibling
from training.request import RunRequest

__all__ = ["DistillRequest", "DistillResult", "student_spec", "teacher_spec", "head_spec", "expert_spec",
           "HEAD_INPUTS", "check_request"]


@dataclass(frozen=True, kw_only=True)
class DistillRequest(RunRequest):
    """What to distil (the ``python -m training.distill`` options as keywords).

    Sizes in pixels, noise in action units (the env's [-1, 1] actions), seeds are episode seeds.
    ``robot``, ``belief``, ``robot_randomization`` and ``joint_sensor`` are the env arguments of the
    same names (``--robot`` ...; :func:`envs.arguments.add_robot_arguments`), in every env the run
    makes (the expert's demonstrations, the head-only episodes, the layouts, the evaluation).
    """

    out: Path
    controller: str = "servo"
    camera: str = "overview"
    image_size: int = 64
    episodes: int = 300
    noise_std: float = 0.2
    visual_randomization: bool = True
    estimator_epochs: int = 15
    estimator_fraction: float = 1.0
    head_epochs: int = 150
    batch_size: int = 128
    learning_rate: float = 1e-3
    keypoints: int = 32
    anchor_weight: float = 10.0
    lift: bool = True
    head_init: Path | None = None
    resume: Path | None = None
    dagger_iterations: int = 0
    dagger_episodes: int = 60
    dagger_beta: float = 0.5
    dagger_epochs: int = 5
    grasp_weight: float = 1.0
    first_image: bool = False
    held_cup: bool = False
    held_full: bool = False
    head_on: str = "estimate"
    head_episodes: int = 0
    layouts: int = 0
    layout_steps: int = 15
    layout_every: int = 5
    layout_grasped: float = 0.3
    eval_episodes: int = 20
    eval_seed: int = 6000
    progress: bool = True
    command: str | None = None
    robot: Path | None = None
    belief: Path | None = None
    robot_randomization: str = "none"
    joint_sensor: str = "exact"


@dataclass
class DistillResult:
    """What a run produced: the policy path, timings (s; ``wall_time_s`` is the training, data
    collection included, up to the saved policy, without the closing evaluation but with the
    stages' evaluations that chose it), the data, the fits (``estimator_val_mm``, ``head_mse``: the
    chosen stage's) and the evaluation."""

    policy: Path
    wall_time_s: float
    collect_time_s: float
    fit_time_s: float
    dataset_steps: int
    expert_success: float
    estimator_val_mm: dict[str, dict[str, float]]
    head_mse: float
    eval: dict[str, Any] = field(default_factory=dict)
    stages: list[dict[str, Any]] = field(default_factory=list)


def student_spec(req: DistillRequest) -> EnvSpec:
    """The env the student acts in (and is evaluated in): the plain ``"rgb"`` observation (with
    ``first_image``, the reset's image too) and the time feature."""
    kwargs: dict[str, Any] = {"camera": req.camera, "image_size": req.image_size, **robot_kwargs(req)}
    if req.first_image:
        kwargs[FIRST_IMAGE] = True
    return EnvSpec(POUR_ENV_ID, obs_mode="rgb", controller=req.controller, env_kwargs=kwargs, time_feature=True)


def teacher_spec(req: DistillRequest) -> EnvSpec:
    """The env the expert's episodes are collected in: the student's with the state beside the
    image and (by default) visual randomisation."""
    return student_spec(req).replace(obs_mode="state+rgb", visual_randomization=req.visual_randomization)


def head_spec(req: DistillRequest) -> EnvSpec:
    """The env of the head-only expert episodes: the state observation with the time feature."""
    return expert_spec(req).replace(time_feature=True)


def expert_spec(req: DistillRequest) -> EnvSpec:
    """The env the scripted expert is made for (its controller and the arm it believes): the state
    observation with the run's robot arguments."""
    return EnvSpec(POUR_ENV_ID, obs_mode="state", controller=req.controller, env_kwargs=robot_kwargs(req))


#: What the head is cloned on: the estimator's output, or the privileged state (see the module docstring).
HEAD_INPUTS = ("estimate", "state")


def _check_resume(req: DistillRequest) -> None:
    """A --resume policy must be an image student made for the same camera, image size, controller,
    memory (``first_image``) and joint readings (``joint_sensor``)."""
    if req.resume is None:
        return
    path = Path(req.resume)
    if req.head_init is not None:
        raise ValueError("--resume and --head-init contradict each other: a resumed student keeps its own head")
    if not path.is_file():
        raise FileNotFoundError(f"--resume {path}: no such file (give an image student's policy.zip)")
    meta = read_meta(path)
    theirs = EnvSpec.from_meta(meta)
    if theirs.obs_mode != "rgb" or "distill" not in meta:
        raise ValueError(f"--resume {path}: not an image student of training.distill "
                         f"({sibling(path, '.json')} has obs_mode {theirs.obs_mode!r})")
    kw = theirs.kwargs()
    for name, want in (("camera", req.camera), ("image_size", req.image_size), ("controller", req.controller)):
        if kw.get(name) != want:
            raise ValueError(f"--resume {path}: its env_kwargs.{name} is {kw.get(name)!r} in "
                             f"{sibling(path, '.json')}, this run's is {want!r}")
    for name, flag in (("held_cup", "--held-cup"), ("held_full", "--held-full")):
        theirs, ours = bool(meta["distill"].get(name, False)), bool(getattr(req, name))
        if theirs != ours:
            raise ValueError(f"--resume {path}: its distill.{name} is {theirs} in {sibling(path, '.json')}, "
                             f"this run's is {ours} ({flag})")
    # What the student observes: its joints as read (the arm it is trained on may change between stages).
    if kw.get("joint_sensor", "exact") != req.joint_sensor:
        raise ValueError(f"--resume {path}: its env_kwargs.joint_sensor is {kw.get('joint_sensor', 'exact')!r} in "
                         f"{sibling(path, '.json')}, this run's is {req.joint_sensor!r} (--joint-sensor)")
    if bool(kw.get(FIRST_IMAGE, False)) != req.first_image:
        raise ValueError(f"--resume {path}: its env_kwargs.{FIRST_IMAGE} is {bool(kw.get(FIRST_IMAGE, False))} in "
                         f"{sibling(path, '.json')}, this run's is {req.first_image} (--first-image)")


def _check_head_init(path: Path | None) -> None:
    if path is None:
        return
    if not Path(path).is_file():
        raise FileNotFoundError(f"--head-init {path}: no such file (give a state policy's zip)")
    spec = EnvSpec.from_meta(read_meta(path))
    if spec.obs_mode != "state" or not spec.time_feature:
        raise ValueError(f"--head-init {path}: need a state policy with the time feature "
                         f"(obs_mode 'state', time_feature true in {sibling(path, '.json')}), "
                         f"got obs_mode {spec.obs_mode!r}")


def check_request(req: DistillRequest) -> None:
    """Refuse bad settings before any env starts (messages name the option and the value)."""
    for name in ("noise_std", "estimator_fraction", "learning_rate", "anchor_weight", "dagger_beta", "grasp_weight",
                 "layout_grasped"):
        argtypes.check_finite(getattr(req, name), f"--{name.replace('_', '-')}")
    req.check_run_fields()
    argtypes.check_seed(req.eval_seed, "--eval-seed")
    check_robot_flags(req)  # --robot, --belief, --robot-randomization, --joint-sensor
    student_spec(req).check_fields({"controller": "--controller"})
    if req.camera not in CAMERAS:
        raise ValueError(f"--camera {req.camera!r}: choose one of {', '.join(CAMERAS)}")
    for name in ("episodes", "image_size", "batch_size"):
        if getattr(req, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(req, name)}")
    if req.keypoints < len(ANCHORS):
        raise ValueError(f"--keypoints must be >= {len(ANCHORS)} (the anchor keypoints), got {req.keypoints}")
    if req.anchor_weight < 0:
        raise ValueError(f"--anchor-weight must be >= 0, got {req.anchor_weight}")
    if req.head_on not in HEAD_INPUTS:
        raise ValueError(f"--head-on {req.head_on!r}: choose one of {', '.join(HEAD_INPUTS)}")
    if req.held_full and not req.held_cup:
        raise ValueError("--held-full needs --held-cup (the held cup's tilt comes from its kinematics)")
    if req.image_size < 16:
        raise ValueError(f"--image-size must be >= 16 (two stride-2 convolutions), got {req.image_size}")
    for name in ("estimator_epochs", "head_epochs", "head_episodes", "dagger_iterations", "eval_episodes",
                 "dagger_epochs", "layouts", "layout_steps"):
        if getattr(req, name) < 0:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(req, name)}")
    if req.head_episodes and req.head_on != "state":
        raise ValueError(f"--head-episodes {req.head_episodes} needs --head-on state: those episodes are run "
                         "without images, so there is no estimate to clone the head on")
    if not 0.0 < req.estimator_fraction <= 1.0:
        raise ValueError(f"--estimator-fraction must be in (0, 1], got {req.estimator_fraction}")
    if not req.grasp_weight > 0:
        raise ValueError(f"--grasp-weight must be > 0, got {req.grasp_weight}")
    if req.grasp_weight != 1.0 and req.estimator_fraction == 1.0:
        raise ValueError(f"--grasp-weight {req.grasp_weight} needs --estimator-fraction < 1: an epoch that visits "
                         "every frame draws each once, whatever its weight")
    if req.layout_every < 1:
        raise ValueError(f"--layout-every must be >= 1, got {req.layout_every}")
    if not 0.0 <= req.layout_grasped <= 1.0:
        raise ValueError(f"--layout-grasped must be in [0, 1], got {req.layout_grasped}")
    if not 0.0 <= req.dagger_beta <= 1.0:
        raise ValueError(f"--dagger-beta must be in [0, 1], got {req.dagger_beta}")
    if req.noise_std < 0 or req.learning_rate <= 0:
        raise ValueError(f"--noise-std must be >= 0 and --learning-rate > 0, got {req.noise_std}, {req.learning_rate}")
    _check_head_init(req.head_init)
    _check_resume(req)
    policy = Path(req.out) / "policy.zip"
    if policy.exists():
        raise FileExistsError(f"{policy} exists: choose a new --out (a finished run is never overwritten)")
    if Path(req.out).exists() and not Path(req.out).is_dir():
        raise ValueError(f"--out {req.out} is a file, not a run folder")


def _check_run_folder(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    try:
        check_output_path(out / "summary.json")
    except OutputPathError as exc:
        raise ValueError(str(exc)) from None
