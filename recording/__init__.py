"""Headless rerun recordings of trials (issue 7).

Every command that runs trials accepts ``--rerun PATH.rrd`` (:func:`add_rerun_argument`)
and writes one recording per invocation through :func:`open_recording`; with no path it
gets the :class:`NullRecorder`, whose calls do nothing. Recording knows no task: the task
hands it an :class:`EpisodePlot` (what to plot) and the arrays to compare. The entity layout is documented in
``docs/recording.md``; :func:`read_recording` reads a file back.
"""

from .camera import CameraRenderer
from .cli import add_rerun_argument, rerun_path
from .paths import RecordingPathError, validate_rrd_path
from .readback import Recording, read_recording
from .comparison import log_comparison, log_simulation
from .recorder import NULL_RECORDER, Episode, NullRecorder, Recorder, open_recording
from .scene import SceneLogger
from .series import JOINT_QUANTITIES, JointSignals
from .spec import EpisodePlot
from .timeline import SIM_TIME, STEP, Timeline
from .trials import StepHookLogger, TrialLogger, step_hook, trial_logger

__all__ = [
    "CameraRenderer",
    "Episode",
    "EpisodePlot",
    "JOINT_QUANTITIES",
    "JointSignals",
    "NULL_RECORDER",
    "TrialLogger",
    "NullRecorder",
    "Recorder",
    "Recording",
    "RecordingPathError",
    "SIM_TIME",
    "STEP",
    "SceneLogger",
    "StepHookLogger",
    "Timeline",
    "add_rerun_argument",
    "log_comparison",
    "log_simulation",
    "trial_logger",
    "open_recording",
    "read_recording",
    "rerun_path",
    "step_hook",
    "validate_rrd_path",
]
