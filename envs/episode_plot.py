"""What a recording of a pour episode shows besides the scene and the joints (:mod:`recording`)."""

from __future__ import annotations

from typing import Any

from . import scene as sc

__all__ = ["RECORDED_INFO", "OBSERVER_TAB", "RECORDED_TABS", "pour_episode_plot"]

#: The info keys a recording plots -> their series.
RECORDED_INFO = {
    "fraction_in_glass": "liquid/fraction_in_glass",
    "fraction_in_container": "liquid/fraction_in_container",
    "fraction_spilled": "liquid/fraction_spilled",
    "is_success": "is_success",
    "cup_ml": "liquid_ml/in_cup",  # the simulator's count, ml ...
    "observed_liquid_ml": "liquid_ml/observed",  # ... and the joint-torque observer's (envs.liquid_observer)
    "observed_liquid_valid": "liquid_ml/observed_valid",  # 0/1: the observer's estimate counts
}
#: The recording's tab for the observer: its estimate, the simulator's count and its validity.
OBSERVER_TAB = "liquid observer (ml; valid 0/1)"
RECORDED_TABS = {RECORDED_INFO[k]: OBSERVER_TAB for k in ("cup_ml", "observed_liquid_ml", "observed_liquid_valid")}


def pour_episode_plot(*, obs_mode: str, camera: str) -> Any:
    """The :class:`recording.EpisodePlot` of a pour env observing in ``obs_mode`` with ``camera``: the
    liquid fractions and success, the liquid as one point cloud, the observation's image (an image
    mode only); the observer's estimate of the liquid in ml against the simulator's count, and its
    validity, on a tab of their own."""
    from recording import EpisodePlot  # the recording layer sits above envs

    return EpisodePlot(
        info_series=RECORDED_INFO, particle_prefix=sc.PARTICLE_PREFIX, particle_entity="liquid",
        obs_images={"image": camera} if obs_mode != "state" else {},
        series_title="reward & liquid", series_tabs=RECORDED_TABS,
    )
