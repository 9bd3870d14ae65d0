//! The one place where errors become Python exceptions. Every one is a `ValueError` whose message
//! starts with the name of the argument it is about.

use std::fmt::Display;

use cgdf_kin::force_closure::ForceClosureError;
use cgdf_kin::gripper::GripperError;
use cgdf_kin::lie::LieError;
use cgdf_kin::mesh::MeshError;
use pyo3::exceptions::PyValueError;
use pyo3::PyErr;

/// A `ValueError` about argument `arg`: `"{arg}: {message}"`.
pub fn value_error(arg: &str, message: impl Display) -> PyErr {
    PyValueError::new_err(format!("{arg}: {message}"))
}

/// A mesh that cannot be built, or a mesh query parameter out of range.
pub fn mesh(e: &MeshError) -> PyErr {
    let arg = match e {
        MeshError::NonFiniteVertex(_) | MeshError::TooLarge(_) => "vertices",
        MeshError::IndexOutOfRange { .. } | MeshError::AllDegenerate(_) => "faces",
        MeshError::Empty { .. } => "mesh",
        MeshError::Parameter {
            name,
            expected,
            value,
        } => return value_error(name, format!("must be {expected}, got {value:?}")),
    };
    value_error(arg, e)
}

/// A gripper that does not exist (about `name`) or a bad pose (about `poses`).
pub fn gripper(poses: &str, e: &GripperError) -> PyErr {
    match e {
        GripperError::Unknown(_) => value_error("name", e),
        GripperError::BadPose { .. } => value_error(poses, e),
    }
}

/// Row `row` of `arg` is not a rotation or rigid transform.
pub fn lie(arg: &str, row: usize, e: &LieError) -> PyErr {
    value_error(arg, format!("row {row}: {e}"))
}

/// Contact set `set` of a force-closure batch is unusable.
pub fn contact_set(set: usize, e: &ForceClosureError) -> PyErr {
    value_error("normals", format!("contact set {set}: {e}"))
}
