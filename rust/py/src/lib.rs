//! `cgdf._kin`: the pyo3 face of `cgdf-kin`. It only validates, converts and releases the GIL;
//! all geometry lives in the pure crate. Import it through `cgdf.kin`, never directly.

mod convert;
mod error;
mod force_closure;
mod gripper;
mod lie;
mod mesh;

use pyo3::prelude::*;

#[pymodule]
fn _kin(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add(
        "ORTHONORMAL_TOLERANCE",
        cgdf_kin::lie::ORTHONORMAL_TOLERANCE,
    )?;
    m.add("SMALL_ANGLE", cgdf_kin::lie::SMALL_ANGLE)?;
    m.add(
        "DA2_RANK_EPSILON",
        cgdf_kin::force_closure::DA2_RANK_EPSILON,
    )?;
    m.add("GRIPPERS", cgdf_kin::gripper::KNOWN.to_vec())?;
    // The input limits (see `cgdf_kin::limits`), refused beyond with a `ValueError`.
    {
        use cgdf_kin::limits as l;
        m.add("MAX_COORDINATE", l::MAX_COORDINATE)?;
        m.add("MAX_BATCH_ROWS", l::MAX_BATCH_ROWS)?;
        m.add("MAX_QUERY_POINTS", l::MAX_QUERY_POINTS)?;
        m.add("MAX_CONE_EDGES", l::MAX_CONE_EDGES)?;
        m.add("MAX_CONTACT_WRENCHES", l::MAX_CONTACT_WRENCHES)?;
        m.add("MAX_FRICTION", l::MAX_FRICTION)?;
        m.add("MIN_TORQUE_RADIUS", l::MIN_TORQUE_RADIUS)?;
        m.add("MAX_AUDIT_PROBES", l::MAX_AUDIT_PROBES)?;
    }
    m.add_function(wrap_pyfunction!(lie::so3_exp, m)?)?;
    m.add_function(wrap_pyfunction!(lie::so3_log, m)?)?;
    m.add_function(wrap_pyfunction!(lie::se3_exp, m)?)?;
    m.add_function(wrap_pyfunction!(lie::se3_log, m)?)?;
    m.add_function(wrap_pyfunction!(lie::se3_inv, m)?)?;
    m.add_function(wrap_pyfunction!(lie::se3_compose, m)?)?;
    m.add_function(wrap_pyfunction!(lie::se3_adjoint, m)?)?;
    m.add_function(wrap_pyfunction!(lie::so3_left_jacobian, m)?)?;
    m.add_function(wrap_pyfunction!(lie::se3_left_jacobian, m)?)?;
    m.add("AMBIGUOUS_WINDING", cgdf_kin::mesh::AMBIGUOUS_WINDING)?;
    m.add_function(wrap_pyfunction!(force_closure::da2_qualities, m)?)?;
    m.add_function(wrap_pyfunction!(force_closure::friction_cone_closure, m)?)?;
    m.add_class::<mesh::PyMesh>()?;
    m.add_class::<gripper::PyGripper>()?;
    Ok(())
}
