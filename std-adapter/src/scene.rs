//! The built-in analytic water scene: the embedded default of `froth demo` and the test input
//! of the whole pipeline.
//!
//! A slab of water particles (y up, metres, rest level y = 0, domain centred on the origin)
//! under a few superposed steep trochoidal (Gerstner) waves, with
//!
//! - a **still part**: the waves rise from (almost) nothing over a ramp along the dominant
//!   wave direction ([`WaveZone`]), so the screen maps hold calm water whose per-frame |Δv| is
//!   below the candidate threshold δ = 1e-5 of METHOD §3 beside breaking water far above it;
//! - **rollers** ([`Vortex`]): tubes of water riding the dominant crests in the breaking zone
//!   and spinning about a horizontal axis with a Lamb–Oseen swirl profile;
//! - a **splash sheet** ([`Splash`]): particles thrown ballistically off the dominant crests,
//!   relaunched periodically.
//!
//! Every position is a closed-form function of the particle's rest data and the time t, and
//! every velocity is the exact time derivative of that map (forward-mode differentiation of the
//! same expressions), so v(t) − v(t − Δt) is the true per-frame acceleration of METHOD §1.
//!
//! **Determinism**: rest data and launch parameters come from a counter-based hash (splitmix64)
//! of (seed, stream, particle id, cycle); sine, cosine and exponential are computed by the
//! polynomial routines of this module from correctly rounded `+ − × ÷ √` and the exact
//! `floor`, `round` and `%` only (no platform libm transcendental, no fused multiply-add, so
//! x86-64-v3 builds give the same bits as baseline ones), and each particle is computed
//! independently of how the columns are split among threads. So a config gives bit-identical
//! frames on every run, machine and thread count.
//!
//! **Cost**: the slab is computed eight particles at a time in auto-vectorised lanes; a
//! 200 000-particle frame takes about 5.5 ms of one core with baseline x86-64 flags and
//! 3.7 ms with `-C target-cpu=x86-64-v3` (release build), split over the rayon pool.

use crate::water::WaterFrame;
use froth_core::{Camera, Error, Result, rng};
use glam::Vec3;
use rayon::prelude::*;
use std::f64::consts::TAU;
use std::ops::Range;

/// Most superposed wave components a [`SceneConfig`] may hold.
pub const MAX_WAVES: usize = 8;

/// Relative lattice jitter: each rest position sits uniformly within ±JITTER/2 of its cell's
/// centre along every axis, so neighbours never coincide. At 0.5 the lattice's rows still
/// show through the depth map where the default camera sees them edge-on (fine vertical
/// stripes in the curvature, the candidates and the wave foam of the demo's frame 61); 1.0
/// removes them, but moves every number measured on this scene.
const JITTER: f32 = 0.5;

/// Particles per parallel task of [`Scene::frame`] (a multiple of [`LANES`]).
const CHUNK: usize = 4096;

/// Slab particles computed together, so the compiler can use SIMD lanes.
const LANES: usize = 8;

// Hash domains, one per use of the random numbers (apart from the core's emission domains).
const STREAM_LATTICE: u64 = 101;
const STREAM_VORTEX: u64 = 102;
const STREAM_SPLASH_PHASE: u64 = 103;
const STREAM_SPLASH_LAUNCH: u64 = 104;

/// One trochoidal (Gerstner) wave component. A rest point a at depth b ≤ 0 (rest y) with
/// horizontal position a_h moves to
///
/// x_h = a_h − d·R·e^{kb}·sin θ,  y = b + A·e^{kb}·cos θ,  θ = k·(d·a_h) − ω·t + φ,
///
/// with k = 2π/λ, R = Q/k, deep-water dispersion ω = √(g·k) and d the unit direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Wave {
    /// A, the vertical amplitude (m): crests rise to +A, troughs sink to −A.
    pub amplitude: f32,
    /// λ, the wavelength (m).
    pub wavelength: f32,
    /// Direction of travel, degrees from +x towards +z.
    pub direction_deg: f32,
    /// Q ∈ [0, 1], the crest sharpness: the horizontal orbit radius is R = Q/k, so Q = 1
    /// makes a cusp. Q = k·A gives the classical trochoid (circular orbits). The sum of Q over
    /// the components must not exceed 1, so the surface never loops over itself.
    pub steepness: f32,
    /// φ, the phase offset (radians).
    pub phase: f32,
}

/// Where the waves are, along the direction of the dominant wave (`waves[0]`); positions are
/// metres from the origin along that direction.
///
/// The wave displacement is scaled by an envelope E: E = `calm` before `rise_start`, a
/// smootherstep rise to 1 at `full`, and 1 after. The breaking zone, where the rollers ride
/// and the splash is launched, starts at `full` and holds as many whole wavelengths of the
/// dominant wave as fit before `breaking_end` (at least one).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WaveZone {
    /// Where the waves start to rise (m).
    pub rise_start: f32,
    /// Where they reach full height and the breaking zone starts (m).
    pub full: f32,
    /// Where the breaking zone ends (m).
    pub breaking_end: f32,
    /// Relative wave height in the still part, in [0, 1].
    pub calm: f32,
}

/// The rollers: one tube of water per dominant crest of the breaking zone, riding on the
/// crest's front face and spinning about the horizontal axis along the crest (the top moving
/// forward, as in a plunging breaker). The swirl is a Lamb–Oseen vortex:
/// v_θ(r) = Γ/(2πr)·(1 − e^{−r²/r_c²}); a roller particle keeps its distance r from the axis
/// and turns at Ω(r) = v_θ(r)/r. When the crests have moved one wavelength every roller jumps
/// back to the crest behind it, so rollers appear at the start of the breaking zone and
/// vanish at its end.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Vortex {
    /// Fraction of all particles that are roller particles, in [0, 1].
    pub fraction: f32,
    /// Radius of a roller tube (m); its particles fill the disc uniformly.
    pub radius: f32,
    /// r_c, the Lamb–Oseen core radius (m).
    pub core_radius: f32,
    /// Peak swirl speed (m/s), reached at r ≈ 1.121·r_c; sets Γ.
    pub peak_speed: f32,
    /// Position of the roller axis relative to the crest: [forward along the dominant
    /// direction, up] (m).
    pub offset: [f32; 2],
}

/// The splash sheet thrown off the dominant crests of the breaking zone. Each splash particle
/// is launched every `period` seconds (at a phase of its own) from a point just ahead of and
/// above a crest, with the velocity of the water there plus a random throw, and flies on a
/// parabola under gravity until its next launch (late in the flight it falls back into the
/// water).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Splash {
    /// Time between two launches of one particle, its flight time (s).
    pub period: f32,
    /// Range [min, max] of the upward launch speed (m/s).
    pub up_speed: [f32; 2],
    /// Range [min, max] of the forward launch speed along the dominant direction, on top of
    /// the water velocity at the crest (m/s).
    pub forward_speed: [f32; 2],
    /// Half-width of the uniform sideways launch speed (m/s).
    pub spread: f32,
}

/// Everything that defines the analytic scene. Units: metres, seconds; y is up.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneConfig {
    /// Total particle count (water slab + rollers + splash), at most `u32::MAX`.
    pub particles: usize,
    /// Extent of the domain along x and z (m), centred on the origin.
    pub domain: [f32; 2],
    /// Depth of the water slab below the rest level y = 0 (m).
    pub depth: f32,
    /// The superposed wave components, 1 to [`MAX_WAVES`]; `waves[0]` is the dominant wave
    /// whose crests carry the rollers and the splash.
    pub waves: Vec<Wave>,
    /// Where the waves rise and break.
    pub zone: WaveZone,
    /// Fraction of all particles in the airborne splash sheet, in [0, 1].
    pub splash_fraction: f32,
    /// How the splash is thrown.
    pub splash: Splash,
    /// The rollers.
    pub vortex: Vortex,
    /// Gravitational acceleration g (m/s²): wave dispersion and splash flight.
    pub gravity: f32,
    /// Seed of the rest-position jitter and of the roller and splash parameters.
    pub seed: u64,
    /// Time between two frames, Δt (s).
    pub frame_dt: f32,
}

impl Default for SceneConfig {
    /// 200 000 particles, 92 % in a 14 m × 7 m × 0.8 m slab (spacing 7.5 cm, radius 3.8 cm),
    /// 3 % in rollers and 5 % in the splash; a 3 m dominant wave along +x, A = 0.3 m and
    /// Q = 0.65, with two shorter oblique waves (ΣQ = 0.9: sharp, near-breaking crests); still
    /// water over the first 3 m on the −x side (E = 2e-5, so |Δv| ≲ 3e-6 < δ = 1e-5), a 3.5 m
    /// rise, and a 6 m breaking zone holding two crests with rollers (r = 25 cm, peak swirl
    /// 1.5 m/s) and splash (up to 2.6 m/s upwards, 0.55 s flights); g = 9.81 m/s², 60 frames
    /// per second.
    fn default() -> Self {
        Self {
            particles: 200_000,
            domain: [14.0, 7.0],
            depth: 0.8,
            waves: vec![
                Wave {
                    amplitude: 0.30,
                    wavelength: 3.0,
                    direction_deg: 0.0,
                    steepness: 0.65,
                    phase: 0.0,
                },
                Wave {
                    amplitude: 0.06,
                    wavelength: 1.7,
                    direction_deg: 25.0,
                    steepness: 0.15,
                    phase: 1.3,
                },
                Wave {
                    amplitude: 0.03,
                    wavelength: 1.1,
                    direction_deg: -35.0,
                    steepness: 0.10,
                    phase: 4.1,
                },
            ],
            zone: WaveZone { rise_start: -4.0, full: -0.5, breaking_end: 5.5, calm: 2e-5 },
            splash_fraction: 0.05,
            splash: Splash {
                period: 0.55,
                up_speed: [1.2, 2.6],
                forward_speed: [0.2, 1.0],
                spread: 0.3,
            },
            vortex: Vortex {
                fraction: 0.03,
                radius: 0.25,
                core_radius: 0.10,
                peak_speed: 1.5,
                offset: [0.25, -0.05],
            },
            gravity: 9.81,
            seed: 0x5eed_f0a3,
            frame_dt: 1.0 / 60.0,
        }
    }
}

/// Index ranges of the particle kinds in every frame (the order never changes, and the index
/// is the particle id).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Populations {
    /// The water slab under the waves.
    pub water: Range<usize>,
    /// The roller particles.
    pub vortex: Range<usize>,
    /// The splash particles.
    pub splash: Range<usize>,
}

impl SceneConfig {
    /// The box foam must stay in (METHOD §11): the water with a 1 m margin, up to 5 m above
    /// the rest level.
    pub fn foam_domain(&self) -> froth_core::lifetime::Domain {
        let (hx, hz) = (0.5 * self.domain[0] + 1.0, 0.5 * self.domain[1] + 1.0);
        froth_core::lifetime::Domain { min: [-hx, -self.depth - 1.0, -hz], max: [hx, 5.0, hz] }
    }

    /// How the particles split into slab, rollers and splash.
    pub fn populations(&self) -> Populations {
        let n = self.particles;
        let share = |f: f32| ((n as f64) * (f.clamp(0.0, 1.0) as f64)).round() as usize;
        let splash = share(self.splash_fraction).min(n);
        let vortex = share(self.vortex.fraction).min(n - splash);
        let water = n - splash - vortex;
        Populations { water: 0..water, vortex: water..water + vortex, splash: water + vortex..n }
    }

    /// Rest spacing of the slab particles, the cube root of slab volume per slab particle
    /// (m).
    pub fn spacing(&self) -> f32 {
        let n = self.populations().water.len().max(1);
        let volume = self.domain[0] as f64 * self.domain[1] as f64 * self.depth as f64;
        cbrt64(volume / n as f64) as f32
    }

    /// Particle radius: half the [`SceneConfig::spacing`], so the particles tile the volume.
    pub fn particle_radius(&self) -> f32 {
        0.5 * self.spacing()
    }

    /// Checks every field; the error names the first field out of range.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &'static str, value: f64, expected: &'static str| {
            Err(Error::InvalidParam { name, value, expected })
        };
        let positive = |name, v: f32| {
            if v.is_finite() && v > 0.0 { Ok(()) } else { bad(name, v as f64, "finite and > 0") }
        };
        let unit = |name, v: f32| {
            if (0.0..=1.0).contains(&v) { Ok(()) } else { bad(name, v as f64, "in [0, 1]") }
        };
        let non_negative = |name, v: f32| {
            if v.is_finite() && v >= 0.0 { Ok(()) } else { bad(name, v as f64, "finite and >= 0") }
        };
        let finite = |name, v: f32| {
            if v.is_finite() { Ok(()) } else { bad(name, v as f64, "finite") }
        };
        if self.particles == 0 || self.particles > u32::MAX as usize {
            return bad("particles", self.particles as f64, "in 1 ..= u32::MAX");
        }
        positive("domain[0]", self.domain[0])?;
        positive("domain[1]", self.domain[1])?;
        positive("depth", self.depth)?;
        if self.waves.is_empty() || self.waves.len() > MAX_WAVES {
            return bad("waves", self.waves.len() as f64, "1 to MAX_WAVES components");
        }
        let mut q_sum = 0.0f32;
        for w in &self.waves {
            non_negative("waves[].amplitude", w.amplitude)?;
            positive("waves[].wavelength", w.wavelength)?;
            finite("waves[].direction_deg", w.direction_deg)?;
            unit("waves[].steepness", w.steepness)?;
            finite("waves[].phase", w.phase)?;
            q_sum += w.steepness;
        }
        if q_sum > 1.0 + 1e-6 {
            return bad("waves[].steepness (sum)", q_sum as f64, "at most 1 summed over the waves");
        }
        let z = &self.zone;
        finite("zone.rise_start", z.rise_start)?;
        finite("zone.full", z.full)?;
        finite("zone.breaking_end", z.breaking_end)?;
        if z.full <= z.rise_start {
            return bad("zone.full", z.full as f64, "greater than zone.rise_start");
        }
        if z.breaking_end <= z.full {
            return bad("zone.breaking_end", z.breaking_end as f64, "greater than zone.full");
        }
        unit("zone.calm", z.calm)?;
        unit("splash_fraction", self.splash_fraction)?;
        let s = &self.splash;
        positive("splash.period", s.period)?;
        for (name, r) in
            [("splash.up_speed", s.up_speed), ("splash.forward_speed", s.forward_speed)]
        {
            finite(name, r[0])?;
            finite(name, r[1])?;
            if r[1] < r[0] {
                return bad(name, r[1] as f64, "a range [min, max] with max >= min");
            }
        }
        non_negative("splash.spread", s.spread)?;
        let v = &self.vortex;
        unit("vortex.fraction", v.fraction)?;
        if self.splash_fraction + v.fraction > 1.0 {
            return bad(
                "vortex.fraction",
                v.fraction as f64,
                "at most 1 − splash_fraction (the fractions share the particles)",
            );
        }
        positive("vortex.radius", v.radius)?;
        positive("vortex.core_radius", v.core_radius)?;
        non_negative("vortex.peak_speed", v.peak_speed)?;
        finite("vortex.offset[0]", v.offset[0])?;
        finite("vortex.offset[1]", v.offset[1])?;
        positive("gravity", self.gravity)?;
        positive("frame_dt", self.frame_dt)?;
        Ok(())
    }
}

/// One wave component with its derived constants.
#[derive(Clone, Copy, Debug, Default)]
struct WaveK {
    /// k·d (wave vector, x and z).
    kx: f32,
    kz: f32,
    /// k.
    k: f32,
    /// ω in f64 (time phase) and f32 (velocities).
    omega64: f64,
    omega: f32,
    /// φ in f64.
    phase64: f64,
    /// R·d and R·ω·d.
    rx: f32,
    rz: f32,
    rwx: f32,
    rwz: f32,
    /// A and A·ω.
    a: f32,
    aw: f32,
}

/// The time-dependent scalars of one instant, shared by all particles.
#[derive(Clone, Copy, Debug)]
struct Clock {
    /// t (s).
    t: f64,
    /// τ_i = (ω_i·t − φ_i) mod 2π, so θ_i = k_i·(d_i·a_h) − τ_i.
    tau: [f32; MAX_WAVES],
    /// Position of the first dominant crest of the breaking zone, along the dominant
    /// direction (m).
    crest: f32,
}

/// Rest data of one roller particle.
#[derive(Clone, Copy, Debug)]
struct RollerRest {
    /// Which crest it rides, as a distance behind the first: j·λ_0.
    crest_offset: f32,
    /// Position across the dominant direction.
    eta: f32,
    /// Distance from the roller axis.
    r: f32,
    /// Angle at t = 0.
    phi0: f32,
    /// Ω(r), the Lamb–Oseen angular velocity.
    omega: f64,
}

/// The analytic scene: rest data of the slab, and everything else derived from the config.
#[derive(Clone, Debug)]
pub struct Scene {
    config: SceneConfig,
    pops: Populations,
    waves: [WaveK; MAX_WAVES],
    n_waves: usize,
    /// Dominant direction d0 (x, z) and the horizontal perpendicular (−d0.z, d0.x).
    dir: [f32; 2],
    perp: [f32; 2],
    /// Half-extent of the domain across the dominant direction.
    half_perp: f32,
    /// 1 / (full − rise_start).
    ramp_inv: f32,
    /// Dominant crests in the breaking zone.
    crests: u32,
    /// Rest data of the roller particles.
    rollers: Vec<RollerRest>,
    /// Rest positions of the slab particles.
    rest_x: Vec<f32>,
    rest_y: Vec<f32>,
    rest_z: Vec<f32>,
    /// E(ξ)·e^{k_i·b} per wave and slab particle (wave-major: entry `i_wave·n_slab + i`),
    /// the time-independent factor of each wave's displacement.
    wave_factor: Vec<f32>,
}

impl Scene {
    /// Builds the scene. Panics with the [`SceneConfig::validate`] error if the config is
    /// invalid; use [`Scene::try_new`] for configs from outside.
    pub fn new(config: SceneConfig) -> Scene {
        match Self::try_new(config) {
            Ok(s) => s,
            Err(e) => panic!("invalid scene config: {e}"),
        }
    }

    /// Builds the scene, or returns the first config error.
    pub fn try_new(config: SceneConfig) -> Result<Scene> {
        config.validate()?;
        let g = config.gravity as f64;
        let mut waves = [WaveK::default(); MAX_WAVES];
        for (wk, w) in waves.iter_mut().zip(&config.waves) {
            let k64 = TAU / w.wavelength as f64;
            let omega64 = (g * k64).sqrt();
            let (sd, cd) = sin_cos((w.direction_deg as f64).to_radians() as f32);
            let k = k64 as f32;
            let omega = omega64 as f32;
            let r = w.steepness / k;
            *wk = WaveK {
                kx: k * cd,
                kz: k * sd,
                k,
                omega64,
                omega,
                phase64: w.phase as f64,
                rx: r * cd,
                rz: r * sd,
                rwx: r * omega * cd,
                rwz: r * omega * sd,
                a: w.amplitude,
                aw: w.amplitude * omega,
            };
        }
        let n_waves = config.waves.len();
        let (sd0, cd0) = sin_cos((config.waves[0].direction_deg as f64).to_radians() as f32);
        let d0 = [cd0, sd0];
        let perp = [-d0[1], d0[0]];
        let [lx, lz] = config.domain;
        let half_perp = 0.5 * (perp[0].abs() * lx + perp[1].abs() * lz);
        let z = config.zone;
        let lambda0 = config.waves[0].wavelength;
        let crests = (((z.breaking_end - z.full) / lambda0).floor() as u32).max(1);
        let v = config.vortex;
        let peak = lamb_oseen_peak_factor();
        let omega_core = v.peak_speed as f64 / (peak * v.core_radius as f64);

        let pops = config.populations();
        let nb = pops.water.len();
        let dims = lattice_dims(&config, nb);
        let mut rest_x = vec![0.0; nb];
        let mut rest_y = vec![0.0; nb];
        let mut rest_z = vec![0.0; nb];
        let mut wave_factor = vec![0.0; nb * n_waves];
        let ramp_inv = 1.0 / (config.zone.full - config.zone.rise_start);
        let cells = (dims[0] * dims[1] * dims[2]) as u128;
        let cell = [lx / dims[0] as f32, config.depth / dims[1] as f32, lz / dims[2] as f32];
        for i in 0..nb {
            let c = (i as u128 * cells / nb as u128) as usize;
            let (cx, cz, cy) = (c % dims[0], (c / dims[0]) % dims[2], c / (dims[0] * dims[2]));
            let u = uniforms::<3>(config.seed, STREAM_LATTICE, i, 0);
            let at = |ci: usize, u: f32, size: f32| (ci as f32 + 0.5 + JITTER * (u - 0.5)) * size;
            rest_x[i] = -0.5 * lx + at(cx, u[0], cell[0]);
            rest_y[i] = -config.depth + at(cy, u[1], cell[1]);
            rest_z[i] = -0.5 * lz + at(cz, u[2], cell[2]);
            let (e, _) = envelope(&config.zone, ramp_inv, d0[0] * rest_x[i] + d0[1] * rest_z[i]);
            for (iw, w) in waves[..n_waves].iter().enumerate() {
                wave_factor[iw * nb + i] = e * exp64(w.k as f64 * rest_y[i] as f64) as f32;
            }
        }
        let rollers = pops
            .vortex
            .clone()
            .map(|i| {
                let u = uniforms::<4>(config.seed, STREAM_VORTEX, i, 0);
                let j = ((u[0] * crests as f32) as u32).min(crests - 1);
                let r = v.radius * u[2].sqrt();
                RollerRest {
                    crest_offset: j as f32 * lambda0,
                    eta: (2.0 * u[1] - 1.0) * half_perp,
                    r,
                    phi0: std::f32::consts::TAU * u[3],
                    omega: omega_core * lamb_oseen_ratio(r as f64 / v.core_radius as f64),
                }
            })
            .collect();
        Ok(Scene {
            ramp_inv,
            config,
            pops,
            waves,
            n_waves,
            dir: d0,
            perp,
            half_perp,
            crests,
            rollers,
            rest_x,
            rest_y,
            rest_z,
            wave_factor,
        })
    }

    /// The config this scene was built from.
    pub fn config(&self) -> &SceneConfig {
        &self.config
    }

    /// Index ranges of the slab, roller and splash particles.
    pub fn populations(&self) -> &Populations {
        &self.pops
    }

    /// Particles per frame.
    pub fn len(&self) -> usize {
        self.config.particles
    }

    /// Always false: a valid scene holds at least one particle.
    pub fn is_empty(&self) -> bool {
        self.config.particles == 0
    }

    /// Fills `out` with frame `k`: positions and velocities at t = k·Δt, the velocities of the
    /// same particles at t − Δt in `prev_*` (so |Δv| is METHOD §1's per-frame acceleration;
    /// for k ≥ 1 they equal frame k − 1's velocities bit for bit), and `id` = index. Resizes
    /// `out` only if its length differs; otherwise nothing is allocated. Runs on the rayon
    /// pool; the result does not depend on the thread count.
    pub fn frame(&self, k: u32, out: &mut WaterFrame) {
        let dt = self.config.frame_dt as f64;
        let t = k as f64 * dt;
        self.fill(t, (k as f64 - 1.0) * dt, out);
    }

    /// A look-at perspective camera (40° vertical field of view) beside the domain, on the
    /// side from which the dominant waves run left to right, turned 15° towards the breaking
    /// zone so the crests' front faces, the rollers and the splash face it, and looking 32°
    /// down at the domain's centre. It stands as close as it can while the whole domain (and
    /// the splash above it) stays on a `width × height` screen with a 3 % margin, so the still
    /// water, the rising waves and the breaking zone are all in view. `spacing` is the node
    /// spacing h in pixels.
    ///
    /// Errors as [`Camera::look_at_perspective`] (a zero screen or spacing, a grid over
    /// [`froth_core::MAX_NODES`]).
    pub fn default_camera(&self, width: u32, height: u32, spacing: f32) -> Result<Camera> {
        let c = &self.config;
        let [lx, lz] = c.domain;
        let amp: f32 = c.waves.iter().map(|w| w.amplitude).sum();
        // Highest splash apex (launch lift ≤ 0.1 m) and roller top above the crests.
        let up = c.splash.up_speed[1].max(0.0);
        let splash_top = 0.1 + up * up / (2.0 * c.gravity);
        let roller_top = c.vortex.offset[1] + c.vortex.radius;
        let top = amp + splash_top.max(roller_top).max(0.0);
        let bottom = -c.depth - amp;
        let size = lx.max(lz).max(top - bottom);
        let target = Vec3::new(0.0, 0.5 * (top + bottom), 0.0);
        let pitch = 32f32.to_radians();
        let yaw = 15f32.to_radians();
        let side = Vec3::new(self.perp[0], 0.0, self.perp[1]);
        let back = side * yaw.cos() + Vec3::new(self.dir[0], 0.0, self.dir[1]) * yaw.sin();
        let view_dir = (back * pitch.cos() + Vec3::Y * pitch.sin()).normalize();
        let corners: [Vec3; 8] = core::array::from_fn(|i| {
            Vec3::new(
                if i & 1 == 0 { -0.5 * lx } else { 0.5 * lx },
                if i & 2 == 0 { bottom } else { top },
                if i & 4 == 0 { -0.5 * lz } else { 0.5 * lz },
            )
        });
        let (fov, margin) = (40f32.to_radians(), 0.03);
        let make = |dist: f32| {
            Camera::look_at_perspective(
                target + view_dir * dist,
                target,
                Vec3::Y,
                fov,
                (0.01 * dist).max(1e-3),
                4.0 * (dist + size),
                width,
                height,
                spacing,
            )
        };
        let fits = |cam: &Camera| {
            let g = cam.grid();
            corners.iter().all(|&p| {
                cam.project_point(p).is_some_and(|s| {
                    let (mx, my) = (margin * g.width, margin * g.height);
                    s.x >= mx && s.x <= g.width - mx && s.y >= my && s.y <= g.height - my
                })
            })
        };
        let (mut lo, mut hi) = (0.1 * size, 100.0 * size);
        if !fits(&make(hi)?) {
            return make(hi);
        }
        for _ in 0..48 {
            let mid = 0.5 * (lo + hi);
            if fits(&make(mid)?) {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        make(hi)
    }

    /// Fills `out` at time `t`, with the previous velocities at `t_prev`.
    fn fill(&self, t: f64, t_prev: f64, out: &mut WaterFrame) {
        out.resize(self.len());
        let now = self.clock(t);
        let prev = self.clock(t_prev);
        let WaterFrame { x, y, z, vx, vy, vz, prev_vx, prev_vy, prev_vz, id } = out;
        (
            x.par_chunks_mut(CHUNK),
            y.par_chunks_mut(CHUNK),
            z.par_chunks_mut(CHUNK),
            vx.par_chunks_mut(CHUNK),
            vy.par_chunks_mut(CHUNK),
            vz.par_chunks_mut(CHUNK),
            prev_vx.par_chunks_mut(CHUNK),
            prev_vy.par_chunks_mut(CHUNK),
            prev_vz.par_chunks_mut(CHUNK),
            id.par_chunks_mut(CHUNK),
        )
            .into_par_iter()
            .enumerate()
            .for_each(|(c, (x, y, z, vx, vy, vz, pvx, pvy, pvz, id))| {
                let base = c * CHUNK;
                let mut cols = [x, y, z, vx, vy, vz, pvx, pvy, pvz];
                let slab_end = self.pops.water.end.clamp(base, base + id.len()) - base;
                for l0 in (0..slab_end).step_by(LANES) {
                    let m = LANES.min(slab_end - l0);
                    let lanes = self.slab_lanes(base + l0, m, &now, &prev);
                    for (col, lane) in cols.iter_mut().zip(&lanes) {
                        if m == LANES {
                            col[l0..l0 + LANES].copy_from_slice(lane);
                        } else {
                            col[l0..l0 + m].copy_from_slice(&lane[..m]);
                        }
                    }
                }
                for l in slab_end..id.len() {
                    let i = base + l;
                    let (p, v, pv) = if i < self.pops.vortex.end {
                        let ((p, v), (_, pv)) = (self.roller(i, &now), self.roller(i, &prev));
                        (p, v, pv)
                    } else {
                        self.splash(i, now.t, prev.t)
                    };
                    for (col, value) in
                        cols.iter_mut().zip([p.x, p.y, p.z, v.x, v.y, v.z, pv.x, pv.y, pv.z])
                    {
                        col[l] = value;
                    }
                }
                for (l, id) in id.iter_mut().enumerate() {
                    *id = (base + l) as u32;
                }
            });
    }

    fn clock(&self, t: f64) -> Clock {
        let mut tau = [0.0f32; MAX_WAVES];
        for (tau, w) in tau.iter_mut().zip(&self.waves[..self.n_waves]) {
            *tau = wrap_tau(w.omega64 * t - w.phase64) as f32;
        }
        let crest = self.crest(tau[0]);
        Clock { t, tau, crest }
    }

    /// First dominant crest at or after `zone.full`: crests sit where θ_0 = 0 mod 2π, i.e.
    /// at ξ = (τ_0 + 2πn)/k_0.
    fn crest(&self, tau0: f32) -> f32 {
        let full = self.config.zone.full;
        let lambda = self.config.waves[0].wavelength;
        full + (tau0 / self.waves[0].k - full).rem_euclid(lambda)
    }

    /// Slab particles `i0 .. i0 + m` (m ≤ [`LANES`]): the Gerstner map and its time
    /// derivative at `now`, and the derivative at `prev`, as the nine output columns. Lanes
    /// past `m` compute on zeros and are dropped; each lane does the same operations whatever
    /// its position, so the block split does not change any bit.
    #[inline]
    fn slab_lanes(&self, i0: usize, m: usize, now: &Clock, prev: &Clock) -> [[f32; LANES]; 9] {
        let nb = self.pops.water.len();
        let lanes = |col: &[f32], i0: usize| -> [f32; LANES] {
            match col.get(i0..i0 + LANES) {
                Some(full) if m == LANES => full.try_into().unwrap_or([0.0; LANES]),
                _ => core::array::from_fn(|l| if l < m { col[i0 + l] } else { 0.0 }),
            }
        };
        let a = [lanes(&self.rest_x, i0), lanes(&self.rest_y, i0), lanes(&self.rest_z, i0)];
        let mut out = [[0.0f32; LANES]; 9];
        for (iw, wk) in self.waves[..self.n_waves].iter().enumerate() {
            let f = lanes(&self.wave_factor, iw * nb + i0);
            let (tau, tau_prev) = (now.tau[iw], prev.tau[iw]);
            for l in 0..LANES {
                let xi = wk.kx * a[0][l] + wk.kz * a[2][l];
                let (sn, cs) = sin_cos(xi - tau);
                let (hs, hc) = (f[l] * sn, f[l] * cs);
                out[0][l] -= wk.rx * hs;
                out[1][l] += wk.a * hc;
                out[2][l] -= wk.rz * hs;
                out[3][l] += wk.rwx * hc;
                out[4][l] += wk.aw * hs;
                out[5][l] += wk.rwz * hc;
                let (sn, cs) = sin_cos(xi - tau_prev);
                let (hs, hc) = (f[l] * sn, f[l] * cs);
                out[6][l] += wk.rwx * hc;
                out[7][l] += wk.aw * hs;
                out[8][l] += wk.rwz * hc;
            }
        }
        for k in 0..3 {
            for l in 0..LANES {
                out[k][l] += a[k][l];
            }
        }
        out
    }

    /// A surface point (rest depth 0) whose rest point `a` moves at `a_dot`: the Gerstner map
    /// and its total time derivative ∂/∂t + (ȧ·∇).
    #[inline]
    fn surface(&self, a: Vec3, a_dot: Vec3, tau: &[f32; MAX_WAVES]) -> (Vec3, Vec3) {
        let (e, de) =
            envelope(&self.config.zone, self.ramp_inv, self.dir[0] * a.x + self.dir[1] * a.z);
        let e_dot = de * (self.dir[0] * a_dot.x + self.dir[1] * a_dot.z);
        let (mut d, mut dd) = (Vec3::ZERO, Vec3::ZERO);
        for (wk, &tau) in self.waves[..self.n_waves].iter().zip(tau) {
            let (sn, cs) = sin_cos(wk.kx * a.x + wk.kz * a.z - tau);
            let th_dot = wk.kx * a_dot.x + wk.kz * a_dot.z - wk.omega;
            d.x -= wk.rx * sn;
            d.y += wk.a * cs;
            d.z -= wk.rz * sn;
            dd.x -= wk.rx * cs * th_dot;
            dd.y -= wk.a * sn * th_dot;
            dd.z -= wk.rz * cs * th_dot;
        }
        (a + e * d, a_dot + e_dot * d + e * dd)
    }

    /// Roller particle `i` at clock `c`.
    fn roller(&self, i: usize, c: &Clock) -> (Vec3, Vec3) {
        let v = &self.config.vortex;
        let RollerRest { crest_offset, eta, r, phi0, omega } =
            self.rollers[i - self.pops.vortex.start];
        let xi = c.crest + crest_offset;
        let fwd = Vec3::new(self.dir[0], 0.0, self.dir[1]);
        let side = Vec3::new(self.perp[0], 0.0, self.perp[1]);
        let speed = self.waves[0].omega / self.waves[0].k;
        let (axis, axis_v) = self.surface(fwd * xi + side * eta, fwd * speed, &c.tau);
        let (sn, cs) = sin_cos(phi0 - wrap_tau(omega * c.t) as f32);
        let omega = omega as f32;
        let p = axis + fwd * (v.offset[0] + r * cs) + Vec3::Y * (v.offset[1] + r * sn);
        let vel = axis_v + (fwd * sn - Vec3::Y * cs) * (r * omega);
        (p, vel)
    }

    /// Splash particle `i`: the launch cycle n and the time since launch at `t`. Cycle n
    /// starts at t_n = (n − u_0)·T, with u_0 the particle's hashed phase.
    #[inline]
    fn splash_cycle(&self, i: usize, t: f64) -> (f64, f32) {
        let period = self.config.splash.period as f64;
        let [u0] = uniforms::<1>(self.config.seed, STREAM_SPLASH_PHASE, i, 0);
        let cycle = (t / period + u0 as f64).floor();
        (cycle, (t - (cycle - u0 as f64) * period) as f32)
    }

    /// Launch point and velocity of splash particle `i` in cycle `cycle` (a function of
    /// (seed, i, cycle) only).
    fn splash_launch(&self, i: usize, cycle: f64) -> (Vec3, Vec3) {
        let cfg = &self.config;
        let s = &cfg.splash;
        let [u0] = uniforms::<1>(cfg.seed, STREAM_SPLASH_PHASE, i, 0);
        let launch = self.clock((cycle - u0 as f64) * s.period as f64);
        let u = uniforms::<7>(cfg.seed, STREAM_SPLASH_LAUNCH, i, cycle as i64 as u64);
        let j = ((u[0] * self.crests as f32) as u32).min(self.crests - 1);
        let xi = launch.crest + j as f32 * cfg.waves[0].wavelength + 0.25 * u[2];
        let eta = (2.0 * u[1] - 1.0) * self.half_perp;
        let fwd = Vec3::new(self.dir[0], 0.0, self.dir[1]);
        let side = Vec3::new(self.perp[0], 0.0, self.perp[1]);
        let (p0, v_water) = self.surface(fwd * xi + side * eta, Vec3::ZERO, &launch.tau);
        let lerp = |r: [f32; 2], u: f32| r[0] + (r[1] - r[0]) * u;
        let p0 = p0 + Vec3::Y * (0.1 * u[3]);
        let v0 = v_water
            + fwd * lerp(s.forward_speed, u[5])
            + Vec3::Y * lerp(s.up_speed, u[4])
            + side * (s.spread * (2.0 * u[6] - 1.0));
        (p0, v0)
    }

    /// Splash particle `i` at `now` (position, velocity) and its velocity at `prev`; the
    /// launch is computed once when both lie in the same cycle.
    fn splash(&self, i: usize, now: f64, prev: f64) -> (Vec3, Vec3, Vec3) {
        let g = Vec3::new(0.0, -self.config.gravity, 0.0);
        let (cycle, since) = self.splash_cycle(i, now);
        let (p0, v0) = self.splash_launch(i, cycle);
        let (cycle_prev, since_prev) = self.splash_cycle(i, prev);
        let v0_prev = if cycle_prev == cycle { v0 } else { self.splash_launch(i, cycle_prev).1 };
        (p0 + v0 * since + g * (0.5 * since * since), v0 + g * since, v0_prev + g * since_prev)
    }
}

/// The wave envelope E(ξ) and dE/dξ (see [`WaveZone`]).
#[inline]
fn envelope(z: &WaveZone, ramp_inv: f32, xi: f32) -> (f32, f32) {
    let s = (xi - z.rise_start) * ramp_inv;
    if s <= 0.0 {
        (z.calm, 0.0)
    } else if s >= 1.0 {
        (1.0, 0.0)
    } else {
        let rise = 1.0 - z.calm;
        let e = s * s * s * (10.0 + s * (-15.0 + 6.0 * s));
        let de = 30.0 * s * s * (1.0 - s) * (1.0 - s) * ramp_inv;
        (z.calm + rise * e, rise * de)
    }
}

/// Lattice dimensions [nx, ny, nz] with at least `n` cells: the fewest cells whose edges all
/// lie within 20 % of the spacing (so few cells stay empty), else the nearest-to-cubic grid.
fn lattice_dims(c: &SceneConfig, n: usize) -> [usize; 3] {
    let ext = [c.domain[0] as f64, c.depth as f64, c.domain[1] as f64];
    let s = c.spacing() as f64;
    let span = |e: f64| {
        let lo = ((e / (1.2 * s)).floor() as usize).max(1);
        lo..=((e / (0.8 * s)).ceil() as usize).max(lo)
    };
    let mut best: Option<(usize, [usize; 3])> = None;
    for nx in span(ext[0]) {
        for ny in span(ext[1]) {
            let nz = n.div_ceil(nx * ny).max(1);
            let edge = ext[2] / nz as f64;
            if !(edge >= 0.8 * s && edge <= 1.2 * s) {
                continue;
            }
            let cells = nx * ny * nz;
            if best.is_none_or(|(m, _)| cells < m) {
                best = Some((cells, [nx, ny, nz]));
            }
        }
    }
    if let Some((_, d)) = best {
        return d;
    }
    let mut d = ext.map(|e| ((e / s).round() as usize).max(1));
    while d[0] * d[1] * d[2] < n {
        let k = (0..3)
            .max_by(|&a, &b| (ext[a] / d[a] as f64).total_cmp(&(ext[b] / d[b] as f64)))
            .unwrap_or(0);
        d[k] += 1;
    }
    d
}

/// x mod 2π in [0, 2π].
#[inline]
fn wrap_tau(x: f64) -> f64 {
    x - (x / TAU).floor() * TAU
}

/// `K` uniforms in [0, 1) from the stream (seed, `domain`, `cycle`, particle `id`) of the
/// core's counter-based hash, so the scene draws its numbers the way the stages do.
#[inline]
fn uniforms<const K: usize>(seed: u64, domain: u64, id: usize, cycle: u64) -> [f32; K] {
    let key = rng::key(seed, domain, cycle, id as u64);
    core::array::from_fn(|k| rng::unit(key, k as u64))
}

/// (sin x, cos x) in f32 from IEEE-exact operations only: Cody–Waite reduction by π/2 (the
/// quadrant rounded with the 1.5·2²³ trick, no libm call, so loops over it vectorise), then
/// Taylor polynomials on [−π/4, π/4] (truncation < 2e-9). Absolute error ≲ 2e-7 for
/// |x| < 1e4.
#[inline(always)]
fn sin_cos(x: f32) -> (f32, f32) {
    const MAGIC: f32 = 12_582_912.0;
    const P1: f32 = 1.570_312_5;
    const P2: f32 = 4.837_513e-4;
    const P3: f32 = 7.549_79e-8;
    let qm = x * std::f32::consts::FRAC_2_PI + MAGIC;
    let q = qm - MAGIC;
    // The low mantissa bits of qm are q mod 4 (|q| < 2²²).
    let quadrant = qm.to_bits();
    let r = ((x - q * P1) - q * P2) - q * P3;
    let r2 = r * r;
    let s = r + r
        * r2
        * (-1.0 / 6.0 + r2 * (1.0 / 120.0 + r2 * (-1.0 / 5040.0 + r2 * (1.0 / 362_880.0))));
    let c = 1.0
        + r2 * (-0.5
            + r2 * (1.0 / 24.0
                + r2 * (-1.0 / 720.0 + r2 * (1.0 / 40_320.0 + r2 * (-1.0 / 3_628_800.0)))));
    let (s, c) = if quadrant & 1 != 0 { (c, s) } else { (s, c) };
    let s = f32::from_bits(s.to_bits() ^ ((quadrant & 2) << 30));
    let c = f32::from_bits(c.to_bits() ^ ((quadrant.wrapping_add(1) & 2) << 30));
    (s, c)
}

/// e^x in f64 from IEEE-exact operations only (for x ≤ 0; 0 below −700). Relative error
/// ≲ 1e-15.
fn exp64(x: f64) -> f64 {
    if x < -700.0 {
        return 0.0;
    }
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    let n = (x * std::f64::consts::LOG2_E).round();
    let r = (x - n * LN2_HI) - n * LN2_LO;
    const INV: [f64; 14] = {
        let mut a = [0.0; 14];
        let mut k = 1;
        while k < 14 {
            a[k] = 1.0 / k as f64;
            k += 1;
        }
        a
    };
    let mut p = 1.0;
    for inv in INV[1..].iter().rev() {
        p = 1.0 + p * r * inv;
    }
    p * f64::from_bits(((n as i64 + 1023) as u64) << 52)
}

/// ∛v in f64 for v > 0 by Newton's iteration from IEEE-exact operations only (the platform
/// `cbrt` need not be correctly rounded).
fn cbrt64(v: f64) -> f64 {
    if !(v > 0.0 && v.is_finite()) {
        return v;
    }
    // Start within a factor 2 of the root: divide the exponent by three.
    let e = ((v.to_bits() >> 52) as i64 & 0x7ff) - 1023;
    let mut y = f64::from_bits(((e.div_euclid(3) + 1023) as u64) << 52);
    for _ in 0..8 {
        y -= (y * y * y - v) / (3.0 * y * y);
    }
    y
}

/// Ω(r)/Ω(0) of the Lamb–Oseen vortex at ρ = r/r_c: (1 − e^{−ρ²})/ρ².
fn lamb_oseen_ratio(rho: f64) -> f64 {
    let x = rho * rho;
    if x < 1e-6 { 1.0 - 0.5 * x } else { (1.0 - exp64(-x)) / x }
}

/// Peak of v_θ(r)/(Ω(0)·r_c) = (1 − e^{−ρ²})/ρ, at ρ² = 1.256 431 (≈ 0.638 17).
fn lamb_oseen_peak_factor() -> f64 {
    let x: f64 = 1.256_431_208_626_17;
    (1.0 - exp64(-x)) / x.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use froth_core::{Capacities, Layout, Params, Workspace};

    /// Every column of a frame as raw bits.
    fn bits(f: &WaterFrame) -> Vec<Vec<u32>> {
        let mut cols: Vec<Vec<u32>> =
            [&f.x, &f.y, &f.z, &f.vx, &f.vy, &f.vz, &f.prev_vx, &f.prev_vy, &f.prev_vz]
                .iter()
                .map(|c| c.iter().map(|v| v.to_bits()).collect())
                .collect();
        cols.push(f.id.clone());
        cols
    }

    fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
        rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(f)
    }

    #[test]
    fn sin_cos_and_exp_match_f64() {
        let mut worst = 0.0f64;
        for i in -200_000..200_000 {
            let x = i as f32 * 1e-4 * 3.7;
            let (s, c) = sin_cos(x);
            let (s64, c64) = (x as f64).sin_cos();
            worst = worst.max((s as f64 - s64).abs()).max((c as f64 - c64).abs());
        }
        assert!(worst < 3e-7, "sin_cos error {worst}");
        for i in 0..10_000 {
            let x = -(i as f64) * 0.01;
            let rel = (exp64(x) - x.exp()).abs() / x.exp();
            assert!(rel < 1e-14, "exp64({x}) rel error {rel}");
        }
        assert!((lamb_oseen_peak_factor() - 0.638_17).abs() < 1e-5);
        for v in [1e-9, 3.36e-4, 0.5, 1.0, 27.0, 1e12] {
            let rel = (cbrt64(v) - f64::cbrt(v)).abs() / f64::cbrt(v);
            assert!(rel < 1e-15, "cbrt64({v}) rel error {rel}");
        }
    }

    /// Same config → same bits, whatever the thread count, with the buffer reused without
    /// reallocation; `prev_*` of frame k are frame k − 1's velocities; another seed differs.
    #[test]
    fn frames_are_bit_identical_across_runs_and_threads() {
        let a = Scene::new(SceneConfig::default());
        let b = Scene::new(SceneConfig::default());
        let mut fa = WaterFrame::default();
        let mut fb = WaterFrame::default();
        for k in [0, 1, 2, 123, 124] {
            in_pool(1, || a.frame(k, &mut fa));
            let ptr = fb.x.as_ptr();
            in_pool(3, || b.frame(k, &mut fb));
            assert!(k == 0 || fb.x.as_ptr() == ptr, "frame {k} reallocated a column");
            assert_eq!(bits(&fa), bits(&fb), "frame {k}");
        }
        assert!(fa.id.iter().enumerate().all(|(i, &id)| id == i as u32));
        // prev of frame 124 == velocity of frame 123.
        b.frame(123, &mut fb);
        let (vx, vy, vz) = (fb.vx.clone(), fb.vy.clone(), fb.vz.clone());
        b.frame(124, &mut fb);
        let same = |p: &[f32], q: &[f32]| p.iter().zip(q).all(|(p, q)| p.to_bits() == q.to_bits());
        assert!(same(&fb.prev_vx, &vx) && same(&fb.prev_vy, &vy) && same(&fb.prev_vz, &vz));
        let other = Scene::new(SceneConfig { seed: 7, ..SceneConfig::default() });
        other.frame(124, &mut fa);
        assert_ne!(bits(&fa)[0], bits(&fb)[0], "the seed must change the rest positions");
    }

    /// The velocity is the time derivative of the position map: a central difference of
    /// positions at t ± ε (ε = 2 ms) agrees within 2e-3 m/s + 1e-3·|v| for the slab, the
    /// rollers and the splash (f32 rounding of the positions contributes ≤ ~3e-4 m/s, the
    /// O(ε²) truncation ≤ ~3e-4 m/s in the roller cores). Splash particles relaunched within
    /// ±ε and rollers jumping to the next crest are skipped; no test time is near a roller
    /// jump.
    #[test]
    fn velocity_is_the_time_derivative_of_position() {
        let scene = Scene::new(SceneConfig::default());
        let pops = scene.populations().clone();
        let dt = scene.config().frame_dt as f64;
        let eps = 2e-3;
        let (mut mid, mut lo, mut hi) =
            (WaterFrame::default(), WaterFrame::default(), WaterFrame::default());
        let mut worst = [0.0f32; 3];
        for k in [0u32, 1, 57, 250, 499] {
            let t = k as f64 * dt;
            let (c_lo, c_hi) = (scene.clock(t - eps).crest, scene.clock(t + eps).crest);
            assert!(c_hi > c_lo, "test time {t} straddles a roller jump; pick another");
            scene.fill(t, t - dt, &mut mid);
            scene.fill(t - eps, t - eps - dt, &mut lo);
            scene.fill(t + eps, t + eps - dt, &mut hi);
            let mut skipped = 0;
            for i in 0..scene.len() {
                if pops.splash.contains(&i)
                    && scene.splash_cycle(i, t - eps).0 != scene.splash_cycle(i, t + eps).0
                {
                    skipped += 1;
                    continue;
                }
                let kind = if pops.water.contains(&i) {
                    0
                } else if pops.vortex.contains(&i) {
                    1
                } else {
                    2
                };
                let v = Vec3::new(mid.vx[i], mid.vy[i], mid.vz[i]);
                let fd = |a: &[f32], b: &[f32]| ((b[i] as f64 - a[i] as f64) / (2.0 * eps)) as f32;
                let fd = Vec3::new(fd(&lo.x, &hi.x), fd(&lo.y, &hi.y), fd(&lo.z, &hi.z));
                let err = (v - fd).length();
                worst[kind] = worst[kind].max(err);
                assert!(
                    err <= 2e-3 + 1e-3 * v.length(),
                    "particle {i} (kind {kind}) at t = {t}: v {v} vs {fd}"
                );
            }
            assert!(skipped <= pops.splash.len() / 50, "{skipped} splash relaunches within ±ε");
        }
        println!("worst |v − FD| (slab, roller, splash): {worst:?}");
        // The previous velocity is the velocity one frame earlier.
        scene.fill(57.0 * dt, 56.0 * dt, &mut mid);
        scene.fill(56.0 * dt, 55.0 * dt, &mut lo);
        assert_eq!(mid.prev_vx, lo.vx);
        assert_eq!(mid.prev_vy, lo.vy);
    }

    #[test]
    fn every_value_is_finite_and_in_the_domain_for_500_frames() {
        let cfg = SceneConfig::default();
        let scene = Scene::new(cfg.clone());
        let mut f = WaterFrame::default();
        let reach = [0.5 * cfg.domain[0] + 2.0, 0.5 * cfg.domain[1] + 1.0];
        for k in 0..=500 {
            scene.frame(k, &mut f);
            for (name, col) in [
                ("x", &f.x),
                ("y", &f.y),
                ("z", &f.z),
                ("vx", &f.vx),
                ("vy", &f.vy),
                ("vz", &f.vz),
                ("prev_vx", &f.prev_vx),
                ("prev_vy", &f.prev_vy),
                ("prev_vz", &f.prev_vz),
            ] {
                assert!(col.iter().all(|v| v.is_finite()), "frame {k}: non-finite {name}");
            }
            assert!(f.x.iter().all(|x| x.abs() < reach[0]), "frame {k}: x out of the domain");
            assert!(f.z.iter().all(|z| z.abs() < reach[1]), "frame {k}: z out of the domain");
            assert!(
                f.y.iter().all(|&y| y > -cfg.depth - 1.0 && y < 2.0),
                "frame {k}: y out of range"
            );
            let speed = |i: usize| Vec3::new(f.vx[i], f.vy[i], f.vz[i]).length();
            assert!((0..f.len()).all(|i| speed(i) < 15.0), "frame {k}: a speed over 15 m/s");
        }
    }

    /// |Δv| per slab particle of a frame, split by the wave zone.
    fn accel(f: &WaterFrame, i: usize) -> f32 {
        Vec3::new(f.vx[i] - f.prev_vx[i], f.vy[i] - f.prev_vy[i], f.vz[i] - f.prev_vz[i]).length()
    }

    fn percentile(sorted: &[f32], p: f64) -> f32 {
        sorted[((sorted.len() - 1) as f64 * p).round() as usize]
    }

    /// The design of the contrast (δ = 1e-5, METHOD §3): the still part is below δ, the
    /// shoaling waves spread over decades above it, the breaking zone is ≥ 1000·δ with the
    /// rollers and splash on top; and seen through the default camera at 480×270, h = 2, the
    /// depth and acceleration maps show both.
    #[test]
    fn default_camera_maps_show_slow_and_fast_water() {
        let cfg = SceneConfig::default();
        let scene = Scene::new(cfg.clone());
        let pops = scene.populations().clone();
        let mut f = WaterFrame::default();
        scene.frame(100, &mut f);
        let delta = 1e-5;

        // Per particle, by region.
        let xi = |i: usize| scene.rest_x[i];
        let still: Vec<f32> = pops
            .water
            .clone()
            .filter(|&i| xi(i) < cfg.zone.rise_start)
            .map(|i| accel(&f, i))
            .collect();
        let still_max = still.iter().fold(0.0f32, |m, &d| m.max(d));
        assert!(!still.is_empty() && still_max < delta, "still water |Δv| up to {still_max}");
        let top = -2.0 * cfg.spacing();
        let mut breaking: Vec<f32> = pops
            .water
            .clone()
            .filter(|&i| xi(i) > cfg.zone.full && scene.rest_y[i] > top)
            .map(|i| accel(&f, i))
            .collect();
        breaking.sort_by(f32::total_cmp);
        let mut rollers: Vec<f32> = pops.vortex.clone().map(|i| accel(&f, i)).collect();
        rollers.sort_by(f32::total_cmp);
        let mut splash: Vec<f32> = pops.splash.clone().map(|i| accel(&f, i)).collect();
        splash.sort_by(f32::total_cmp);
        let g_dt = cfg.gravity * cfg.frame_dt;
        println!(
            "|Δv| still max {still_max:e}; breaking surface p05 {} p50 {}; rollers p50 {} p95 {}; splash p50 {}",
            percentile(&breaking, 0.05),
            percentile(&breaking, 0.5),
            percentile(&rollers, 0.5),
            percentile(&rollers, 0.95),
            percentile(&splash, 0.5),
        );
        assert!(percentile(&breaking, 0.05) > 1e3 * delta);
        assert!(
            (percentile(&splash, 0.5) - g_dt).abs() < 1e-3 * g_dt,
            "splash flies ballistically"
        );
        assert!(
            percentile(&rollers, 0.95) > 2.0 * percentile(&breaking, 0.5),
            "roller cores spin fast"
        );

        // Through the camera.
        let cam = scene.default_camera(480, 270, 2.0).unwrap();
        let params = Params::for_radius(cfg.particle_radius());
        let layout = Layout::new(cam.grid(), Capacities::water_only(f.len()));
        let mut memory = vec![0u64; layout.bytes().div_ceil(8)];
        let mut ws = Workspace::from_pod(layout, &mut memory).unwrap();
        let (ps, _) = ws.project_and_splat(&cam, &params, &f.view().unwrap()).unwrap();
        assert!(ps.kept as f64 > 0.5 * ps.input as f64, "{ps:?}");
        let kept_splash =
            ws.projected().src.iter().filter(|&&s| pops.splash.contains(&(s as usize))).count();
        assert!(kept_splash as f64 > 0.9 * pops.splash.len() as f64, "splash off screen");
        let maps = ws.maps();
        let covered: Vec<usize> =
            (0..maps.depth.len()).filter(|&n| maps.depth[n].is_finite()).collect();
        assert!(
            covered.len() as f64 > 0.2 * maps.depth.len() as f64,
            "the water covers little of the screen"
        );
        let mut d: Vec<f32> = covered.iter().map(|&n| maps.accel[n]).collect();
        d.sort_by(f32::total_cmp);
        let frac =
            |p: &dyn Fn(f32) -> bool| d.iter().filter(|&&v| p(v)).count() as f64 / d.len() as f64;
        let (below, above) = (frac(&|v| v < delta), frac(&|v| v > 1e3 * delta));
        let (p20, p95) = (percentile(&d, 0.2), percentile(&d, 0.95));
        let speed: Vec<f32> = covered
            .iter()
            .map(|&n| Vec3::new(maps.vel_x[n], maps.vel_y[n], maps.vel_z[n]).length())
            .collect();
        let slow = speed.iter().filter(|&&s| s < 0.01).count() as f64 / speed.len() as f64;
        let fast = speed.iter().filter(|&&s| s > 1.0).count() as f64 / speed.len() as f64;
        println!(
            "covered {} nodes: D < δ {below:.3}, D > 1000δ {above:.3}, p20 {p20:e}, p95 {p95:e}; \
             speed < 1 cm/s {slow:.3}, > 1 m/s {fast:.3}",
            d.len()
        );
        assert!(below > 0.10, "still water below δ on {below} of the covered nodes");
        assert!(above > 0.5, "breaking water above 1000·δ on {above} of the covered nodes");
        assert!(p95 >= 10.0 * p20 && p95 > 1e3 * delta, "p20 {p20}, p95 {p95}");
        assert!(slow > 0.10 && fast > 0.2, "slow {slow}, fast {fast}");
    }

    /// The slab particles tile the slab: radius = spacing / 2, every rest point inside, an
    /// even count per octant, and spacing³ × count = volume.
    #[test]
    fn rest_lattice_tiles_the_slab() {
        let cfg = SceneConfig::default();
        let scene = Scene::new(cfg.clone());
        let n = scene.populations().water.len();
        let s = cfg.spacing();
        assert_eq!(cfg.particle_radius(), 0.5 * s);
        let volume = cfg.domain[0] * cfg.domain[1] * cfg.depth;
        assert!((s * s * s * n as f32 / volume - 1.0).abs() < 1e-4);
        let [hx, hz] = [0.5 * cfg.domain[0], 0.5 * cfg.domain[1]];
        let mut octants = [0usize; 8];
        for i in 0..n {
            let (x, y, z) = (scene.rest_x[i], scene.rest_y[i], scene.rest_z[i]);
            assert!(
                x.abs() < hx && z.abs() < hz && y < 0.0 && y > -cfg.depth,
                "rest point {i} outside"
            );
            octants[(x > 0.0) as usize
                | ((z > 0.0) as usize) << 1
                | ((y > -0.5 * cfg.depth) as usize) << 2] += 1;
        }
        for c in octants {
            assert!((c as f64 / (n as f64 / 8.0) - 1.0).abs() < 0.03, "octants {octants:?}");
        }
        // Neighbours in adjacent cells of a lattice row never come closer than (1 − JITTER)
        // cells along the row, and the lattice leaves under 0.5 % of its cells empty.
        let dims = lattice_dims(&cfg, n);
        let cells = dims[0] * dims[1] * dims[2];
        assert!(cells >= n && (cells as f64) < 1.005 * n as f64, "{dims:?} for {n}");
        let cell_of = |i: usize| (i as u128 * cells as u128 / n as u128) as usize;
        let cell = cfg.domain[0] / dims[0] as f32;
        let mut row_min = f32::MAX;
        for i in 1..n {
            let (c0, c1) = (cell_of(i - 1), cell_of(i));
            if c1 == c0 + 1 && c1 % dims[0] != 0 {
                row_min = row_min.min(scene.rest_x[i] - scene.rest_x[i - 1]);
            }
        }
        assert!(row_min > (1.0 - JITTER) * cell * 0.999, "{row_min} vs cell {cell}");
    }

    /// The waves live where the zone says: negligible displacement in the still part, crests
    /// and troughs in the breaking zone.
    #[test]
    fn waves_rise_from_still_water_to_breaking_crests() {
        let cfg = SceneConfig::default();
        let scene = Scene::new(cfg.clone());
        let mut f = WaterFrame::default();
        scene.frame(40, &mut f);
        let water = scene.populations().water.clone();
        let still_disp = water
            .clone()
            .filter(|&i| scene.rest_x[i] < cfg.zone.rise_start)
            .map(|i| (f.x[i] - scene.rest_x[i]).abs().max((f.y[i] - scene.rest_y[i]).abs()))
            .fold(0.0f32, f32::max);
        assert!(still_disp < 1e-4, "still water moved {still_disp} m");
        let top = -cfg.spacing();
        let ys: Vec<f32> = water
            .filter(|&i| scene.rest_x[i] > cfg.zone.full && scene.rest_y[i] > top)
            .map(|i| f.y[i])
            .collect();
        let (lo, hi) = ys.iter().fold((f32::MAX, f32::MIN), |(lo, hi), &y| (lo.min(y), hi.max(y)));
        let a0 = cfg.waves[0].amplitude;
        assert!(hi > 0.8 * a0 && lo < -0.8 * a0, "breaking zone surface spans only [{lo}, {hi}]");
    }

    #[test]
    fn bad_configs_are_named_errors() {
        let name = |c: SceneConfig| match Scene::try_new(c) {
            Err(Error::InvalidParam { name, .. }) => name,
            other => panic!("expected an InvalidParam, got {:?}", other.map(|_| ())),
        };
        let d = SceneConfig::default;
        assert_eq!(name(SceneConfig { particles: 0, ..d() }), "particles");
        assert_eq!(name(SceneConfig { depth: f32::NAN, ..d() }), "depth");
        assert_eq!(name(SceneConfig { waves: vec![], ..d() }), "waves");
        let mut c = d();
        c.waves[1].steepness = 0.5;
        assert_eq!(name(c), "waves[].steepness (sum)");
        let mut c = d();
        c.waves[0].wavelength = -1.0;
        assert_eq!(name(c), "waves[].wavelength");
        let mut c = d();
        c.zone.full = c.zone.rise_start;
        assert_eq!(name(c), "zone.full");
        assert_eq!(name(SceneConfig { splash_fraction: 0.99, ..d() }), "vortex.fraction");
        assert_eq!(name(SceneConfig { frame_dt: 0.0, ..d() }), "frame_dt");
        assert!(Scene::try_new(d()).is_ok());
    }

    /// A small scene with every population still gives valid frames (lane tails, one crest).
    #[test]
    fn tiny_scenes_work() {
        for n in [1, 7, 9, 40, 4099] {
            let cfg = SceneConfig { particles: n, domain: [3.0, 1.0], ..SceneConfig::default() };
            let scene = Scene::new(cfg);
            let mut f = WaterFrame::default();
            scene.frame(3, &mut f);
            assert_eq!(f.len(), n);
            assert!(f.x.iter().chain(&f.vy).chain(&f.prev_vz).all(|v| v.is_finite()));
        }
    }
}
