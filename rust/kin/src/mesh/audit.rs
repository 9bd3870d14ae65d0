//! A per-mesh check of the inside/outside sign against the exact winding number.

use nalgebra::Point3;
use rayon::prelude::*;

use super::{Mesh, MeshError, SignMethod};
use crate::limits::{MAX_AUDIT_PROBES, MAX_COORDINATE};

/// Exact winding numbers farther than this from every integer mark a probe as *ambiguous*: the
/// surface does not close around it (holes, open sheets), so inside is a matter of the ½ cut.
const AMBIGUOUS_FROM_INTEGER: f64 = 0.1;

/// Result of [`Mesh::sign_audit`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignAudit {
    /// The sign method under audit.
    pub method: SignMethod,
    /// Probes drawn.
    pub drawn: usize,
    /// Probes kept: farther than the band from the surface.
    pub probes: usize,
    /// Kept probes where [`Mesh::contains`] or the sign of [`Mesh::signed_distance`] differs from
    /// exact winding number > ½.
    pub disagreements: usize,
    /// Kept probes inside by the exact winding number.
    pub inside: usize,
    /// Kept probes whose exact winding number is farther than 0.1 from every integer (the
    /// surface is open around them).
    pub ambiguous: usize,
    /// Largest distance to the surface of a disagreeing probe (0 when none disagrees).
    pub worst_distance: f64,
    /// Largest difference between the fast and the exact winding number over the kept probes.
    pub max_winding_error: f64,
}

impl Mesh {
    /// Audits the sign on `n_points` probes drawn uniformly (seeded by `seed`) in the bounding
    /// box grown by `band` plus 5 % of its diagonal on every side. Probes within `band` of the
    /// surface are dropped; on the rest, [`Mesh::contains`] and the sign of
    /// [`Mesh::signed_distance`] are compared with the exact winding number
    /// ([`Mesh::winding_number`] > ½). Costs `n_points × faces` solid angles.
    ///
    /// # Arguments
    /// - `n_points`: probes to draw (≥ 1).
    /// - `seed`: seed of the probe positions; the same seed gives the same probes.
    /// - `band`: distance to the surface (m, ≥ 0) within which probes are not judged.
    ///
    /// # Errors
    /// [`MeshError::Parameter`] when `n_points` is 0 or above [`MAX_AUDIT_PROBES`], or `band` is
    /// negative, not finite or above [`MAX_COORDINATE`].
    ///
    /// # Examples
    /// ```
    /// use cgdf_kin::mesh::{box_mesh, Mesh};
    /// let (v, f) = box_mesh([0.5, 0.5, 0.5]);
    /// let audit = Mesh::new(&v, &f).unwrap().sign_audit(500, 0, 1e-3).unwrap();
    /// assert_eq!(audit.disagreements, 0);
    /// assert!(audit.probes > 400 && audit.inside > 0 && audit.ambiguous == 0);
    /// ```
    pub fn sign_audit(
        &self,
        n_points: usize,
        seed: u64,
        band: f64,
    ) -> Result<SignAudit, MeshError> {
        if n_points == 0 || n_points > MAX_AUDIT_PROBES {
            return Err(MeshError::Parameter {
                name: "n_points",
                expected: "at least 1 and at most MAX_AUDIT_PROBES = 100000",
                value: n_points as f64,
            });
        }
        if !(0.0..=MAX_COORDINATE).contains(&band) {
            return Err(MeshError::Parameter {
                name: "band",
                expected: "finite and >= 0 and at most MAX_COORDINATE = 1e6",
                value: band,
            });
        }
        let (min, max) = self.bounds();
        let grow = band + 0.05 * self.diagonal;
        let mut rng = SplitMix64(seed);
        let probes: Vec<Point3<f64>> = (0..n_points)
            .map(|_| {
                Point3::from(std::array::from_fn(|i| {
                    let (lo, hi) = (min[i] - grow, max[i] + grow);
                    lo + (hi - lo) * rng.unit()
                }))
            })
            .collect();
        let judged: Vec<Option<Probe>> = probes
            .par_iter()
            .map(|p| {
                let c = self.closest_point(p);
                if c.distance <= band {
                    return None;
                }
                let exact = self.winding_number(p);
                let inside = exact > 0.5;
                Some(Probe {
                    wrong: c.inside != inside || self.contains(p) != inside,
                    inside,
                    ambiguous: (exact - exact.round()).abs() > AMBIGUOUS_FROM_INTEGER,
                    distance: c.distance,
                    winding_error: (self.fast_winding_number(p) - exact).abs(),
                })
            })
            .collect();
        let mut audit = SignAudit {
            method: self.sign_method(),
            drawn: n_points,
            probes: 0,
            disagreements: 0,
            inside: 0,
            ambiguous: 0,
            worst_distance: 0.0,
            max_winding_error: 0.0,
        };
        for probe in judged.into_iter().flatten() {
            audit.probes += 1;
            audit.inside += usize::from(probe.inside);
            audit.ambiguous += usize::from(probe.ambiguous);
            audit.max_winding_error = audit.max_winding_error.max(probe.winding_error);
            if probe.wrong {
                audit.disagreements += 1;
                audit.worst_distance = audit.worst_distance.max(probe.distance);
            }
        }
        Ok(audit)
    }
}

/// What one kept probe showed.
struct Probe {
    /// The fast sign disagrees with the exact winding number.
    wrong: bool,
    /// Inside by the exact winding number.
    inside: bool,
    /// The exact winding number is far from every integer.
    ambiguous: bool,
    /// Distance to the surface.
    distance: f64,
    /// |fast − exact| winding number.
    winding_error: f64,
}

/// SplitMix64 (Steele, Lea & Flood 2014): a small, seedable, portable generator, so probe
/// positions depend on the seed alone.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1) with 53 random bits.
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::box_mesh;

    #[test]
    fn audit_is_seeded_and_validates_its_arguments() {
        let (v, f) = box_mesh([0.5, 0.2, 0.1]);
        let mesh = Mesh::new(&v, &f).unwrap();
        let a = mesh.sign_audit(300, 5, 0.01).unwrap();
        assert_eq!(a, mesh.sign_audit(300, 5, 0.01).unwrap());
        assert_ne!(a, mesh.sign_audit(300, 6, 0.01).unwrap());
        assert_eq!(a.drawn, 300);
        assert!(a.probes < 300 && a.probes > 200, "{a:?}");
        assert_eq!((a.disagreements, a.ambiguous), (0, 0));
        assert!(mesh.sign_audit(0, 0, 0.0).is_err());
        assert!(mesh.sign_audit(10, 0, -1.0).is_err());
        assert!(mesh.sign_audit(10, 0, f64::NAN).is_err());
    }

    #[test]
    fn an_open_box_has_ambiguous_probes() {
        let (v, mut f) = box_mesh([0.5, 0.5, 0.5]);
        f.truncate(10); // drop the two triangles of the -x face
        let a = Mesh::new(&v, &f)
            .unwrap()
            .sign_audit(2000, 1, 1e-3)
            .unwrap();
        assert!(a.ambiguous > 0, "{a:?}");
        assert_eq!(a.disagreements, 0, "{a:?}");
    }
}
