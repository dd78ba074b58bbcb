"""Identification: MuJoCo trials, friction models and fits, forward simulation, and inertia +
friction identification from robot logs (``python -m dynamics fit-friction|simulate|make-log|identify``)."""
