//! Method parameters (METHOD §14) and capacities. Every field carries its METHOD.md symbol;
//! [`Params::validate`] rejects out-of-range values with [`Error::InvalidParam`] before any work.

use crate::error::{Error, Result};

/// Which area the emission count of METHOD §6 ("Resolution independence") is scaled by.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum EmissionArea {
    /// A = the triangle's screen area in pixels², A_ref = h_ref²/2 (METHOD §6, default): at the
    /// default spacing the paper's "γ·d̄ per triangle" holds exactly and the foam density on
    /// screen does not depend on h.
    #[default]
    Screen,
    /// A = the back-projected world area, A_ref = [`Params::world_reference_area`]: the foam per
    /// square metre does not depend on the camera.
    World,
}

/// How the density stage removes redundant foam (METHOD §10 step 4).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DensityRemoval {
    /// No removal; the density stage only spreads clumps and ages hidden foam.
    Off,
    /// Remove a visible particle with probability 1 − ρ_max/ρ_f, drawn from the hash of its
    /// stable id and the frame (METHOD §10 step 4 as written).
    Random,
    /// [`DensityRemoval::Random`] with the foam no frame has shown yet (age 0) removed first:
    /// with ρ_new the density of that foam and ρ_shown = ρ_f − ρ_new the rest's, foam already
    /// shown is removed with probability 1 − ρ_max/ρ_shown (only where it alone exceeds
    /// ρ_max) and new foam with 1 − max(ρ_max − ρ_shown, 0)/ρ_new, so the expected density
    /// left is ρ_max, as with `Random`, but foam that has appeared stays and new foam fills
    /// the gaps. Fewer shown particles fade out, so the pool holds less fading foam.
    ///
    /// *Decision* (default): METHOD §10 leaves the rule open beyond its intent, "without
    /// visible loss", and §11 asks for little popping. Against the unthinned pictures (§10
    /// step 6, `std-adapter/tests/visual_loss.rs`) this rule is closer than `Random` at every
    /// quarter of the run while keeping 3.6× less foam alive, and the foam it removes is
    /// mostly foam no frame has shown, so less of what is on screen pops. On the dam break
    /// it keeps half the foam alive and the frame is faster; on the built-in scene more of
    /// its foam is visible, so the density stage costs more (benches/RESULTS.md).
    #[default]
    RandomNewFirst,
    /// Keep the `per_node` longest-lived visible particles nearest each grid node and remove the
    /// rest (deterministic without random numbers).
    KeepLongest {
        /// N_max, particles kept per node.
        per_node: u32,
    },
}

impl DensityRemoval {
    /// The rule's name in a config file (`density_removal`): "off", "random",
    /// "random_new_first" or "keep_longest".
    pub fn name(&self) -> &'static str {
        match self {
            DensityRemoval::Off => "off",
            DensityRemoval::Random => "random",
            DensityRemoval::RandomNewFirst => "random_new_first",
            DensityRemoval::KeepLongest { .. } => "keep_longest",
        }
    }
}

/// How the water is sampled at the foam (METHOD §8 velocity, §7 neighbour count, §9a ω and η).
/// The workspace is carved for one of them ([`crate::Layout::for_sampler`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum WaterSampler {
    /// An SPH query over the water particles within h_k of each foam particle
    /// ([`crate::neighbors`], METHOD §8 as written): ≈ 200 candidates per foam particle.
    Particles,
    /// Trilinear interpolation of a node grid of spacing h_k/2 the water is splatted onto once
    /// per frame ([`crate::water_grid`]): 8 node reads per foam particle (default).
    /// *Decision*: in the trade-off report (benches/results/tradeoff.md) the whole frame runs
    /// 2.4–2.7× faster than with `Particles` (built-in scene 722 → 266 ms, dam break 519 → 214
    /// ms) for a foam-picture PSNR within 0.2 dB (20.6 → 20.5, 18.8 → 18.6 dB) and a foam drift
    /// within 0.3 cm (2.3 → 2.6, 8.0 → 8.1 cm) of it, on the Pareto front of both; METHOD §13's
    /// angular momentum needs `Particles`.
    #[default]
    Grid,
}

/// The tunable parameters of every stage (METHOD §1–§11, §13, §14). Lengths are
/// in the solver's units (metres in the examples), screen quantities in pixels, times in seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// r, the water particle radius used by the splat (METHOD §1, eq. 3). Use the solver radius
    /// (×1.5 for the wider footprint of the \[M07\] port).
    pub particle_radius: f32,
    /// `radius_ndc_half` (METHOD §1): use the exact 0.5·W factor in eq. 3 (NDC spans 2 units).
    pub radius_ndc_half: bool,
    /// z_max, the depth-jump threshold for silhouettes and triangle rejection (METHOD §2, §4),
    /// in depth-map units (z'). Default 10·r_p with r_p = 1.5·r.
    pub depth_jump: f32,
    /// δ, the acceleration threshold of candidate nodes (METHOD eq. 6), on the per-frame |Δv|.
    /// Default 1e-5.
    pub accel_threshold: f32,
    /// δ_κ, the optional curvature threshold of candidate nodes (METHOD §3): a node also needs
    /// |H| > δ_κ. Default 0 = off, so the mask is exactly eq. 6 (a curvature map passed with
    /// δ_κ = 0 is not read).
    pub curvature_threshold: f32,
    /// ε of the control mask (METHOD §13): δ_ij = δ / max(M_ij, ε). Default 1e-3, in (0, 1].
    pub control_epsilon: f32,
    /// γ, the Weber-proxy weight: foam particles per triangle = γ·d̄ (METHOD eq. 10). Default 12.
    pub weber_weight: f32,
    /// n_max, the cap on foam particles emitted per triangle per frame (METHOD §6, §14).
    /// Default 32.
    pub max_per_triangle: u32,
    /// Which area scales the emission count (METHOD §6). Default [`EmissionArea::Screen`].
    pub emission_area: EmissionArea,
    /// h_ref, the reference node spacing in pixels: A_ref = h_ref²/2 in
    /// [`EmissionArea::Screen`] mode (METHOD §6). Default 2 px.
    pub reference_spacing: f32,
    /// A_ref in [`EmissionArea::World`] mode (METHOD §6), in world units². INFERRED default:
    /// half a square of one particle diameter, (2r)²/2.
    pub world_reference_area: f32,
    /// ε_v, the spawn velocity jitter as a fraction of U (METHOD §6, §14): the jitter of each
    /// velocity component is uniform in ±ε_v·U. Default 0.05.
    pub velocity_jitter: f32,
    /// U, the scene speed scale in m/s (METHOD §7, §14). Default 1 m/s.
    pub speed_scale: f32,
    /// τ_hi / U: water faster than τ_hi makes wave foam (METHOD §7). Emitted foam starts as wave
    /// foam iff its triangle's water speed is ≥ τ_hi. Default 1.0.
    pub wave_speed_high: f32,
    /// τ_lo / U: foam slower than τ_lo becomes surface foam (METHOD §7 hysteresis). Default 0.7;
    /// must not exceed `wave_speed_high`.
    pub wave_speed_low: f32,
    /// Lmin, the shortest initial lifetime in s (METHOD §6, \[I12\]). Default 2 s.
    pub lifetime_min: f32,
    /// Lmax, the longest initial lifetime in s (METHOD §6, \[I12\]). Default 5 s.
    pub lifetime_max: f32,
    /// d_ref of L0 = Lmin + clamp(d̄/d_ref, 0, 1)·ξ·(Lmax − Lmin) (METHOD §6), on the per-frame
    /// |Δv|. INFERRED default 0.1 m/s per frame (≈ the velocity change of free fall over one
    /// 60 Hz frame, i.e. a splash).
    pub lifetime_accel_ref: f32,
    /// Take U as ½ of the 95th percentile of this frame's water speed instead of
    /// `speed_scale` (METHOD §7; resolution-independent). Default false.
    pub speed_from_percentile: bool,
    /// Classify by the foam particle's own speed instead of the water speed at its position
    /// (METHOD §7 "alternatively"). Default false.
    pub classify_by_foam_speed: bool,
    /// h_k / r: the support of the interpolation kernel, h_k = `kernel_support`·r (METHOD §8,
    /// \[I12\]). Default 4.
    pub kernel_support: f32,
    /// How the water is sampled at the foam (METHOD §8). Default [`WaterSampler::Grid`].
    pub water_sampler: WaterSampler,
    /// V_j = m_j/ρ_j of the vorticity sum (METHOD §9a), the same for every water particle.
    /// Default (2r)³ (a lattice of spacing 2r).
    pub particle_volume: f32,
    /// ε of ω_L = (I + ε·h_k²)⁻¹ L (METHOD §13), relative to h_k². Default 10⁻⁴.
    pub angular_regularisation: f32,
    /// n_spray: foam with fewer water neighbours within h_k is airborne spray (METHOD §7,
    /// \[I12\]). Default 6.
    pub spray_neighbors: u32,
    /// k_d, the per-step drag of wave foam toward the water velocity, in (0, 1] (METHOD §8,
    /// \[I12\]). Default 0.8.
    pub wave_drag: f32,
    /// D_s, the surface-foam diffusion in m²/s (METHOD §8). Default 1e-4.
    pub surface_diffusion: f32,
    /// k_b, the buoyancy of submerged surface foam in units of g (METHOD §8, \[I12\]).
    /// Default 2.
    pub buoyancy: f32,
    /// ε_vc, the vorticity-confinement strength of the wave-foam correction (METHOD §9a).
    /// Default 0.1.
    pub vorticity_confinement: f32,
    /// α_κ / U, the curvature (DSD-like) force of the wave-foam correction (METHOD §9b).
    /// Default 0.5.
    pub curvature_force: f32,
    /// κ_ref, the curvature normalisation of METHOD §9b, in 1/length. Default 1/(4r).
    pub curvature_ref: f32,
    /// β_pos, the blend toward the visible surface of the wave-foam position correction
    /// (METHOD §9d), in [0, 1]. Default 0.5.
    pub position_blend: f32,
    /// ε_z, the depth tolerance of the surface tests (METHOD §8, §9d, §10), in depth-map units
    /// z' (≈ eye-space length for OpenGL-style perspective). Default 2r.
    pub surface_tolerance: f32,
    /// α_L, the angular-momentum boost of wave foam (METHOD §13, Appl. Sci. 2022). Default 0
    /// (off).
    pub angular_momentum: f32,
    /// λ_w, the extra lifetime decay of wave foam (METHOD §8, §11). Default 1.5.
    pub wave_decay: f32,
    /// Gravity in world units per s² (spray, buoyancy). Default (0, −9.81, 0).
    pub gravity: [f32; 3],
    /// r_s / h, the radius of the foam-density kernel in nodes (METHOD §10 step 2). Default 2.
    pub density_radius: f32,
    /// ρ_max, the screen density above which visible foam is redundant (METHOD §10 step 4).
    /// Default 4.
    pub density_max: f32,
    /// How redundant foam is removed (METHOD §10 step 4). Default
    /// [`DensityRemoval::RandomNewFirst`].
    pub density_removal: DensityRemoval,
    /// Removed foam fades out over T_out instead of vanishing (METHOD §11 anti-popping),
    /// except foam removed in the frame it was emitted, which no frame has shown: that is
    /// deleted (see [`crate::density`] step 4). Default true.
    pub removal_fade: bool,
    /// λ_ρ, the clump-spreading step along −∇ρ in nodes (METHOD §10 step 5). Default 0.1.
    pub density_spread: f32,
    /// k_v, the share of the spreading displacement added to the velocity as Δx/Δt
    /// (METHOD §10 step 5). Default 0.
    pub density_velocity: f32,
    /// λ_hidden ≥ 1: foam hidden under the water surface ages this many times faster
    /// (METHOD §10 step 1). Default 2; 1 is off.
    pub hidden_ageing: f32,
    /// The density stage runs only when more than this many foam particles are alive
    /// (DESIGN "Skip what the scene does not need"). Default 0: whenever foam is alive.
    pub density_budget: u32,
    /// Longest frame step the advection takes, in s: a longer `dt` is clamped to it (and
    /// counted), so foam time runs slower than the water's rather than blowing up (METHOD §8).
    /// Default 0.1 s.
    pub max_dt: f32,
    /// T_in, the fade-in time of the rendered alpha (METHOD §11). Default 0.1 s.
    pub fade_in: f32,
    /// T_out, the fade-out time of the rendered alpha (METHOD §11). Default 0.3 s.
    pub fade_out: f32,
    /// Seed of the counter-based random numbers (emission, jitter, diffusion).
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
            curvature_threshold: 0.0,
            control_epsilon: 1e-3,
            weber_weight: 12.0,
            max_per_triangle: 32,
            emission_area: EmissionArea::Screen,
            reference_spacing: 2.0,
            world_reference_area: 0.5 * (2.0 * r) * (2.0 * r),
            velocity_jitter: 0.05,
            speed_scale: 1.0,
            wave_speed_high: 1.0,
            wave_speed_low: 0.7,
            lifetime_min: 2.0,
            lifetime_max: 5.0,
            lifetime_accel_ref: 0.1,
            speed_from_percentile: false,
            classify_by_foam_speed: false,
            kernel_support: 4.0,
            water_sampler: WaterSampler::Grid,
            particle_volume: 8.0 * r * r * r,
            angular_regularisation: 1e-4,
            spray_neighbors: 6,
            wave_drag: 0.8,
            surface_diffusion: 1e-4,
            buoyancy: 2.0,
            vorticity_confinement: 0.1,
            curvature_force: 0.5,
            curvature_ref: 1.0 / (4.0 * r),
            position_blend: 0.5,
            surface_tolerance: 2.0 * r,
            angular_momentum: 0.0,
            wave_decay: 1.5,
            gravity: [0.0, -9.81, 0.0],
            density_radius: 2.0,
            density_max: 4.0,
            density_removal: DensityRemoval::RandomNewFirst,
            removal_fade: true,
            density_spread: 0.1,
            density_velocity: 0.0,
            hidden_ageing: 2.0,
            density_budget: 0,
            max_dt: 0.1,
            fade_in: 0.1,
            fade_out: 0.3,
            seed: 0x5eed_f0a3,
        }
    }

    /// Checks every field; the error names the first field out of range.
    pub fn validate(&self) -> Result<()> {
        positive("particle_radius", self.particle_radius)?;
        positive("depth_jump", self.depth_jump)?;
        non_negative("accel_threshold", self.accel_threshold)?;
        non_negative("curvature_threshold", self.curvature_threshold)?;
        positive("control_epsilon", self.control_epsilon)?;
        if self.control_epsilon > 1.0 {
            return Err(invalid("control_epsilon", self.control_epsilon, "in (0, 1]"));
        }
        non_negative("weber_weight", self.weber_weight)?;
        positive("reference_spacing", self.reference_spacing)?;
        positive("world_reference_area", self.world_reference_area)?;
        non_negative("velocity_jitter", self.velocity_jitter)?;
        positive("speed_scale", self.speed_scale)?;
        non_negative("wave_speed_low", self.wave_speed_low)?;
        non_negative("wave_speed_high", self.wave_speed_high)?;
        if self.wave_speed_low > self.wave_speed_high {
            return Err(invalid("wave_speed_low", self.wave_speed_low, "at most wave_speed_high"));
        }
        non_negative("lifetime_min", self.lifetime_min)?;
        non_negative("lifetime_max", self.lifetime_max)?;
        if self.lifetime_max < self.lifetime_min {
            return Err(invalid("lifetime_max", self.lifetime_max, "at least lifetime_min"));
        }
        positive("lifetime_accel_ref", self.lifetime_accel_ref)?;
        positive("kernel_support", self.kernel_support)?;
        positive("kernel_support·particle_radius", self.kernel_support * self.particle_radius)?;
        non_negative("particle_volume", self.particle_volume)?;
        positive("angular_regularisation", self.angular_regularisation)?;
        positive("wave_drag", self.wave_drag)?;
        if self.wave_drag > 1.0 {
            return Err(invalid("wave_drag", self.wave_drag, "in (0, 1]"));
        }
        non_negative("surface_diffusion", self.surface_diffusion)?;
        non_negative("buoyancy", self.buoyancy)?;
        non_negative("vorticity_confinement", self.vorticity_confinement)?;
        non_negative("curvature_force", self.curvature_force)?;
        positive("curvature_ref", self.curvature_ref)?;
        non_negative("position_blend", self.position_blend)?;
        if self.position_blend > 1.0 {
            return Err(invalid("position_blend", self.position_blend, "in [0, 1]"));
        }
        non_negative("surface_tolerance", self.surface_tolerance)?;
        non_negative("angular_momentum", self.angular_momentum)?;
        if self.water_sampler == WaterSampler::Grid && self.angular_momentum > 0.0 {
            let expected = "0 with water_sampler = Grid (METHOD §13 needs the particle sampler)";
            return Err(invalid("angular_momentum", self.angular_momentum, expected));
        }
        non_negative("wave_decay", self.wave_decay)?;
        for (name, g) in ["gravity.x", "gravity.y", "gravity.z"].into_iter().zip(self.gravity) {
            finite(name, g)?;
        }
        positive("density_radius", self.density_radius)?;
        positive("density_max", self.density_max)?;
        if let DensityRemoval::KeepLongest { per_node: 0 } = self.density_removal {
            return Err(invalid("density_removal.per_node", 0.0, "at least 1"));
        }
        non_negative("density_spread", self.density_spread)?;
        non_negative("density_velocity", self.density_velocity)?;
        if !(self.hidden_ageing >= 1.0 && self.hidden_ageing.is_finite()) {
            return Err(invalid("hidden_ageing", self.hidden_ageing, "finite and >= 1"));
        }
        positive("max_dt", self.max_dt)?;
        non_negative("fade_in", self.fade_in)?;
        non_negative("fade_out", self.fade_out)?;
        // Products the stages form once per frame must stay finite too.
        finite("reference_spacing² / 2", 0.5 * self.reference_spacing * self.reference_spacing)?;
        finite("velocity_jitter·speed_scale", self.velocity_jitter * self.speed_scale)?;
        let tau = self.wave_speed_high * self.speed_scale;
        finite("(wave_speed_high·speed_scale)²", tau * tau)?;
        finite("lifetime_max − lifetime_min", self.lifetime_max - self.lifetime_min)?;
        Ok(())
    }
}

impl Default for Params {
    /// Defaults for the dam-break radius r = 0.0125 m.
    fn default() -> Self {
        Self::for_radius(0.0125)
    }
}

fn invalid(name: &'static str, v: f32, expected: &'static str) -> Error {
    Error::InvalidParam { name, value: v as f64, expected }
}

fn positive(name: &'static str, v: f32) -> Result<()> {
    if v.is_finite() && v > 0.0 { Ok(()) } else { Err(invalid(name, v, "finite and > 0")) }
}

fn non_negative(name: &'static str, v: f32) -> Result<()> {
    if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(invalid(name, v, "finite and >= 0")) }
}

fn finite(name: &'static str, v: f32) -> Result<()> {
    if v.is_finite() { Ok(()) } else { Err(invalid(name, v, "finite (the factors are too large)")) }
}

/// Fixed capacities the workspace is laid out for. Overflow is never an error: emission thins
/// uniformly to the free space and the stats say how much was dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Capacities {
    /// Most water particles per frame.
    pub water: usize,
    /// Most marching-squares triangles per frame (METHOD §4).
    pub triangles: usize,
    /// Most foam particles alive (the foam pool, METHOD §6).
    pub foam: usize,
}

impl Capacities {
    /// Room for `water` particles and no triangles or foam: enough for projection, splat and
    /// curvature.
    pub fn water_only(water: usize) -> Self {
        Self { water, triangles: 0, foam: 0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_are_named() {
        let d = Params::default();
        assert_eq!(d.validate(), Ok(()));
        assert_eq!((d.accel_threshold, d.weber_weight, d.max_per_triangle), (1e-5, 12.0, 32));
        assert_eq!((d.curvature_threshold, d.velocity_jitter, d.speed_scale), (0.0, 0.05, 1.0));
        assert_eq!((d.lifetime_min, d.lifetime_max, d.reference_spacing), (2.0, 5.0, 2.0));
        assert_eq!(d.emission_area, EmissionArea::Screen);
        let named = |p: Params, name: &str| {
            assert!(
                matches!(p.validate(), Err(Error::InvalidParam { name: n, .. }) if n == name),
                "{name}: {:?}",
                p.validate()
            );
        };
        named(Params { particle_radius: 0.0, ..d }, "particle_radius");
        named(Params { accel_threshold: f32::NAN, ..d }, "accel_threshold");
        named(Params { curvature_threshold: -1.0, ..d }, "curvature_threshold");
        named(Params { control_epsilon: 0.0, ..d }, "control_epsilon");
        named(Params { control_epsilon: 2.0, ..d }, "control_epsilon");
        named(Params { weber_weight: f32::INFINITY, ..d }, "weber_weight");
        named(Params { reference_spacing: 0.0, ..d }, "reference_spacing");
        named(Params { world_reference_area: -1.0, ..d }, "world_reference_area");
        named(Params { velocity_jitter: f32::NAN, ..d }, "velocity_jitter");
        named(Params { speed_scale: 0.0, ..d }, "speed_scale");
        named(Params { wave_speed_low: 1.5, ..d }, "wave_speed_low");
        named(Params { lifetime_max: 1.0, ..d }, "lifetime_max");
        named(Params { lifetime_accel_ref: 0.0, ..d }, "lifetime_accel_ref");
        named(Params { reference_spacing: 1e30, ..d }, "reference_spacing² / 2");
        named(Params { kernel_support: 0.0, ..d }, "kernel_support");
        let grid = Params { water_sampler: WaterSampler::Grid, ..d };
        assert_eq!(grid.validate(), Ok(()));
        named(Params { angular_momentum: 0.5, ..grid }, "angular_momentum");
        named(
            Params { kernel_support: 1e38, particle_radius: 1e3, ..d },
            "kernel_support·particle_radius",
        );
        named(Params { density_max: 0.0, ..d }, "density_max");
        let keep_none = DensityRemoval::KeepLongest { per_node: 0 };
        named(Params { density_removal: keep_none, ..d }, "density_removal.per_node");
        named(Params { hidden_ageing: 0.5, ..d }, "hidden_ageing");
    }
}
