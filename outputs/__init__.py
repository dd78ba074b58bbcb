"""What every command writes, in one place: output-path checks, JSON, provenance, statistics.

The bottom layer of the project: it imports nothing from ``assets``, ``dynamics``,
``envs``, ``training`` or ``recording``, and all of them may import it.

* :func:`check_output_path`: refuse an output path before any work starts.
* :func:`check_output_dir`: the same for an output folder (created if missing).
* :func:`write_json` / :func:`to_jsonable`: JSON without NaN or Infinity (they become null).
* :func:`atomic_write`, :func:`save_npz_atomic`, :func:`write_text_atomic`, :func:`copy_atomic`,
  :class:`AtomicOutput`: every file complete or absent (temporary file + rename); a failure is
  one :class:`OutputWriteError` (``cannot write PATH: REASON``).
* :func:`provenance`: CPU model, library versions and git commit of the machine that ran.
* :func:`error_stats`: the one error-statistic schema ``{mean, median, p90, p95, max, n}``.
* :func:`episode_summary`: the one runner summary (success_rate, n_episodes, seeds, statistics).
* :func:`write_video`: the one video writer (MP4 or GIF by suffix).
"""

from .atomic import (AtomicOutput, OutputWriteError, atomic_write, copy_atomic, save_npz_atomic,
                     write_bytes_atomic, write_text_atomic)
from .jsonio import to_jsonable, write_json
from .paths import VIDEO_SUFFIXES, OutputPathError, check_cli_outputs, check_output_dir, check_output_path
from .provenance import provenance
from .stats import ERROR_STAT_KEYS, error_stats, paired_success_difference
from .summary import episode_summary
from .video import write_video

__all__ = [
    "AtomicOutput",
    "atomic_write",
    "copy_atomic",
    "OutputWriteError",
    "save_npz_atomic",
    "write_bytes_atomic",
    "write_text_atomic",
    "check_cli_outputs",
    "ERROR_STAT_KEYS",
    "OutputPathError",
    "check_output_dir",
    "check_output_path",
    "episode_summary",
    "error_stats",
    "paired_success_difference",
    "provenance",
    "to_jsonable",
    "VIDEO_SUFFIXES",
    "write_json",
    "write_video",
]
