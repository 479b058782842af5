use crate::error::Result;
use crate::foam::{FoamKind, FoamPool};
use crate::lifetime::{AgeConsts, Domain, LifetimeStats, remove};
use crate::params::Params;
use crate::real::Real;

/// Reference lifetime stage (METHOD §11) in precision `R`; see [`crate::lifetime`].
pub fn age<R: Real>(
    params: &Params,
    dt: f32,
    domain: &Domain,
    pool: &mut FoamPool,
) -> Result<LifetimeStats> {
    let k = AgeConsts::<R>::new(params, dt)?;
    let c = pool.live_mut();
    for i in 0..c.id.len() {
        let rate = if c.kind[i] == FoamKind::Wave as u8 { k.wave_dt } else { k.dt };
        c.life[i] = (R::from_f32(c.life[i]) - rate).to_f32();
        c.age[i] = (R::from_f32(c.age[i]) + k.dt).to_f32();
    }
    Ok(remove(domain, pool))
}
