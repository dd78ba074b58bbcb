"""Headless rerun recordings of trials (issue 7).

Every command that runs trials accepts ``--rerun PATH.rrd`` (:func:`add_rerun_argument`)
and writes one recording per invocation through :func:`open_recording`; with no path it
gets a :class:`NullRecorder` whose calls do nothing. The entity layout is documented in
``docs/recording.md``; :func:`read_recording` reads a file back.
"""

from .camera import CameraRenderer
from .cli import add_rerun_argument, rerun_path
from .paths import RecordingPathError, validate_rrd_path
from .readback import Recording, read_recording
from .recorder import (
    INFO_FRACTIONS,
    SIM_TIME,
    STEP,
    Episode,
    NullEpisode,
    NullRecorder,
    Recorder,
    open_recording,
)
from .scene import SceneLogger
from .series import JOINT_QUANTITIES, JointSignals
from .simulation import log_simulation
from .trials import NullTrialLogger, StepHookLogger, TrialLogger, step_hook, trial_logger

__all__ = [
    "CameraRenderer",
    "Episode",
    "INFO_FRACTIONS",
    "JOINT_QUANTITIES",
    "JointSignals",
    "NullTrialLogger",
    "TrialLogger",
    "NullEpisode",
    "NullRecorder",
    "Recorder",
    "Recording",
    "RecordingPathError",
    "SIM_TIME",
    "STEP",
    "SceneLogger",
    "StepHookLogger",
    "add_rerun_argument",
    "log_simulation",
    "trial_logger",
    "open_recording",
    "read_recording",
    "rerun_path",
    "step_hook",
    "validate_rrd_path",
]
