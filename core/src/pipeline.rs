//! The whole frame (DESIGN "Stages"): [`Stages`] says which optional stages may run.

/// The optional stages of a frame as a bit set (DESIGN "Stages"). Projection and splat always
/// run: every other stage reads their maps. A stage that is on still does not run when nothing
/// reads its output (curvature without a curvature threshold or wave force, wave forces
/// without wave foam, density below its budget); the frame's stats say what was skipped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Stages(u16);

impl Stages {
    /// Nothing optional: the frame only projects and splats.
    pub const NONE: Self = Self(0);
    /// Curvature map (METHOD §2), for the candidate mask's δ_κ and the wave-foam force.
    pub const CURVATURE: Self = Self(1 << 0);
    /// Candidate mask, marching squares, back-projection and emission (METHOD §3–6).
    pub const SOURCES: Self = Self(1 << 1);
    /// Surface / wave / spray classification (METHOD §7).
    pub const CLASSIFY: Self = Self(1 << 2);
    /// Advection of every kind (METHOD §8).
    pub const ADVECT: Self = Self(1 << 3);
    /// The wave-pattern velocity and position corrections of wave foam (METHOD §9).
    pub const WAVE_CORRECTION: Self = Self(1 << 4);
    /// The angular-momentum boost of wave foam (METHOD §13; also needs α_L > 0).
    pub const ANGULAR_MOMENTUM: Self = Self(1 << 5);
    /// The screen-space foam density: removal, spreading, hidden ageing (METHOD §10).
    pub const DENSITY: Self = Self(1 << 6);
    /// Ageing and deletion of dead and out-of-domain foam (METHOD §11).
    pub const LIFETIME: Self = Self(1 << 7);
    /// Every stage.
    pub const ALL: Self = Self((1 << 8) - 1);
    /// Every stage with its name, in pipeline order (for configs and reports).
    pub const NAMED: [(&'static str, Self); 8] = [
        ("curvature", Self::CURVATURE),
        ("sources", Self::SOURCES),
        ("classify", Self::CLASSIFY),
        ("advect", Self::ADVECT),
        ("wave_correction", Self::WAVE_CORRECTION),
        ("angular_momentum", Self::ANGULAR_MOMENTUM),
        ("density", Self::DENSITY),
        ("lifetime", Self::LIFETIME),
    ];

    /// Whether every stage of `other` is on.
    pub const fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    /// These stages and `other`.
    pub const fn with(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }

    /// These stages without `other`.
    pub const fn without(self, other: Self) -> Self {
        Self(self.0 & !other.0)
    }

    /// The raw bits (bit k is `NAMED[k]`).
    pub const fn bits(self) -> u16 {
        self.0
    }
}

impl Default for Stages {
    /// Every stage on.
    fn default() -> Self {
        Self::ALL
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_operations_and_names_cover_every_bit() {
        let all = Stages::NAMED.iter().fold(Stages::NONE, |s, &(_, b)| s.with(b));
        assert_eq!(all, Stages::ALL);
        let s = Stages::ALL.without(Stages::DENSITY);
        assert!(!s.contains(Stages::DENSITY) && s.contains(Stages::SOURCES));
        assert!(s.contains(Stages::NONE));
        assert_eq!(s.with(Stages::DENSITY), Stages::default());
    }
}
