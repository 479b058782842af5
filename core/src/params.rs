//! Method parameters (METHOD §14) and capacities. Every field carries its METHOD.md symbol;
//! [`Params::validate`] rejects out-of-range values with [`Error::InvalidParam`] before any work.

use crate::error::{Error, Result};

/// The tunable parameters of the stages implemented so far (METHOD §1–§6, §14). Lengths are in
/// the solver's units (metres in the examples), screen quantities in pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// r, the water particle radius used by the splat (METHOD §1, eq. 3). Use the solver radius
    /// (×1.5 for the wider footprint of the [M07] port).
    pub particle_radius: f32,
    /// `radius_ndc_half` (METHOD §1): use the exact 0.5·W factor in eq. 3 (NDC spans 2 units).
    pub radius_ndc_half: bool,
    /// z_max, the depth-jump threshold for silhouettes and triangle rejection (METHOD §2, §4),
    /// in depth-map units (z'). Default 10·r_p with r_p = 1.5·r.
    pub depth_jump: f32,
    /// δ, the acceleration threshold of candidate nodes (METHOD eq. 6), on the per-frame |Δv|.
    pub accel_threshold: f32,
    /// γ, the Weber-proxy weight: foam particles per triangle = γ·d̄ (METHOD eq. 10).
    pub weber_weight: f32,
    /// Seed of the counter-based random numbers (emission, jitter).
    pub seed: u64,
}

impl Params {
    /// METHOD §14 defaults for water particles of radius `r`.
    pub fn for_radius(r: f32) -> Self {
        Self {
            particle_radius: r,
            radius_ndc_half: true,
            depth_jump: 10.0 * 1.5 * r,
            accel_threshold: 1e-5,
            weber_weight: 12.0,
            seed: 0x5eed_f0a3,
        }
    }

    /// Checks every field; the error names the first field out of range.
    pub fn validate(&self) -> Result<()> {
        positive("particle_radius", self.particle_radius)?;
        positive("depth_jump", self.depth_jump)?;
        non_negative("accel_threshold", self.accel_threshold)?;
        non_negative("weber_weight", self.weber_weight)?;
        Ok(())
    }
}

impl Default for Params {
    /// Defaults for the dam-break radius r = 0.0125 m.
    fn default() -> Self {
        Self::for_radius(0.0125)
    }
}

fn positive(name: &'static str, v: f32) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParam { name, value: v as f64, expected: "finite and > 0" })
    }
}

fn non_negative(name: &'static str, v: f32) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParam { name, value: v as f64, expected: "finite and >= 0" })
    }
}

/// Fixed capacities the workspace is laid out for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Capacities {
    /// Most water particles per frame.
    pub water: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_are_named() {
        assert_eq!(Params::default().validate(), Ok(()));
        let p = Params { particle_radius: 0.0, ..Params::default() };
        assert!(matches!(p.validate(), Err(Error::InvalidParam { name: "particle_radius", .. })));
        let p = Params { accel_threshold: f32::NAN, ..Params::default() };
        assert!(matches!(p.validate(), Err(Error::InvalidParam { name: "accel_threshold", .. })));
    }
}
