"""Learning from the scripted expert without RL: distilling it into an image student.

- ``distill_request`` : what a run is asked (:class:`DistillRequest`), the envs it makes, its result
  and the checks made before any env starts.
- ``distill_data``    : the expert's image episodes as a :class:`Dataset`, the layout scenes and the
  head-only state episodes.
- ``distill_labels``  : what is measured on the expert's episodes beyond its actions (anchor image
  positions, the grasp moment, the held cup's pose, the pour onset).
- ``distill_fits``    : the estimator's and the head's fits, their errors and the student model.
- ``distill_run``     : one run: collect, fit, DAgger, choose a stage, save and evaluate.

The command line is :mod:`training.distill`.
"""
