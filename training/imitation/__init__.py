"""Learning from the scripted expert without RL: demonstrations and cloning for SB3 actors, and
distilling the expert into an image student.

- ``demos``           : expert demonstrations, behaviour cloning (BC) and DAgger for SB3 actors.
- ``minibatch``       : the one minibatch loop (Adam, cosine decay) every fit here goes through.
- ``distill_request`` : what a run is asked (:class:`DistillRequest`), the envs it makes, its result
  and the checks made before any env starts.
- ``distill_data``    : the expert's image episodes as a :class:`Dataset`, the layout scenes and the
  head-only state episodes.
- ``distill_labels``  : what is measured on the expert's episodes beyond its actions (anchor image
  positions, the grasp moment, the held cup's pose, the pour onset).
- ``distill_fits``    : the estimator's and the head's fits, their errors and the student model.
- ``distill_run``     : one run: collect, fit, DAgger, choose a stage, save and evaluate.
- ``graft_run``       : a state policy's actor grafted onto a student's estimator.

The command lines are :mod:`training.distill` and :mod:`training.graft`; the student's network is
:mod:`training.image_policy` (left at that path: saved students pickle its ``StateEstimator``).
"""
