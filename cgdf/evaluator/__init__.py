"""The grasp evaluator: a small network over the object's point cloud, read in each gripper's
frame, that scores single grasps (collision, jaw contacts, antipodal within the friction cone)
and arm sets (friction-cone force closure of all their contacts). It needs only the cloud, so it
ranks and guides where there is no mesh.

- :class:`EvaluatorConfig` and :class:`GraspEvaluator` (:mod:`cgdf.evaluator.network`);
- :func:`save_evaluator` / :func:`load_evaluator` (:mod:`cgdf.evaluator.checkpoint`);
- :func:`grasp_log_success` / :func:`set_log_success`: numpy in, log-probabilities out.

It is trained on labelled grasps (``cgdf evaluator label`` then ``cgdf evaluator train``, see
:mod:`cgdf.train.evaluator`).
"""

from cgdf.evaluator.checkpoint import EVALUATOR_FORMAT, load_evaluator, save_evaluator
from cgdf.evaluator.network import (EvaluatorConfig, GraspEvaluator, grasp_log_success,
                                    set_log_success)

__all__ = ["EVALUATOR_FORMAT", "EvaluatorConfig", "GraspEvaluator", "grasp_log_success",
           "load_evaluator", "save_evaluator", "set_log_success"]
