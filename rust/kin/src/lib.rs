//! Geometry core of cgdf: SE(3) Lie-group maps, triangle-mesh queries, parallel-jaw gripper
//! collision and contacts, and force-closure algebra. Pure Rust, no Python; the `cgdf-py` crate
//! binds it as `cgdf._kin`.
//!
//! Units are metres and radians throughout; SE(3) tangent vectors are ordered `[ρ, ω]`.
#![warn(missing_docs)]

pub mod force_closure;
pub mod gripper;
pub mod hull;
pub mod lie;
pub mod limits;
pub mod mesh;
