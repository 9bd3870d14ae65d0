"""The grasp evaluator: a small network over the object's point cloud, read in each gripper's
frame, that scores single grasps (collision, jaw contacts, antipodal within the friction cone)
and arm sets (friction-cone force closure of all their contacts). It needs only the cloud, so it
ranks and guides where there is no mesh.

- :class:`EvaluatorConfig` and :class:`GraspEvaluator` (:mod:`cgdf.evaluator.network`);
- :func:`save_evaluator` / :func:`load_evaluator` (:mod:`cgdf.evaluator.checkpoint`);
- :func:`grasp_log_success` / :func:`set_log_success`: numpy in, log-probabilities out;
  :func:`regions_log_success`: grasps sampled per region, each row read with its region (for an
  evaluator with ``region_bit``, VCGS's).

It is trained on labelled grasps (``cgdf evaluator label`` then ``cgdf evaluator train``, see
:mod:`cgdf.train.evaluator`): the generator's own samples (the CGDF way) or the dataset's grasps
on target regions with perturbed and random negatives (the VCGS way, ``--source dataset``).
"""

from cgdf.evaluator.checkpoint import EVALUATOR_FORMAT, load_evaluator, save_evaluator
from cgdf.evaluator.network import (EvaluatorConfig, GraspEvaluator, grasp_log_success,
                                    region_masks, regions_log_success, set_log_success)

__all__ = ["EVALUATOR_FORMAT", "EvaluatorConfig", "GraspEvaluator", "grasp_log_success",
           "load_evaluator", "region_masks", "regions_log_success", "save_evaluator",
           "set_log_success"]
