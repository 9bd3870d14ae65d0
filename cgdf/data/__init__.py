"""Grasp data: DA²-style labelling, the h5 file format, dataset generation and (in
:mod:`cgdf.data.torch_dataset`, which imports torch) the training dataset."""

from cgdf.data.grasp_file import GraspFile, GraspFileError, read_grasp_file, write_grasp_file
from cgdf.data.labelling import LabelConfig, PairLabels, label_object
from cgdf.data.make import ObjectSpec, make_dataset, object_specs

__all__ = [
    "GraspFile",
    "GraspFileError",
    "LabelConfig",
    "ObjectSpec",
    "PairLabels",
    "label_object",
    "make_dataset",
    "object_specs",
    "read_grasp_file",
    "write_grasp_file",
]
