use crate::classify::{ClassifyConsts, ClassifyInput, ClassifyStats};
use crate::error::Result;
use crate::params::Params;
use crate::real::Real;

/// Reference classification (METHOD §7), one particle at a time in precision `R`; see
/// [`crate::classify`].
pub fn classify<R: Real>(
    params: &Params,
    u: f32,
    input: &ClassifyInput,
    kind: &mut [u8],
) -> Result<ClassifyStats> {
    let k = ClassifyConsts::<R>::new(params, u)?;
    let vel = if k.by_foam_speed { input.foam_vel } else { input.water_vel };
    let mut stats = ClassifyStats::default();
    for (i, kind) in kind.iter_mut().enumerate() {
        let [x, y, z] = [R::from_f32(vel[0][i]), R::from_f32(vel[1][i]), R::from_f32(vel[2][i])];
        let next = k.decide(*kind, x * x + y * y + z * z, input.neighbors[i]);
        stats.by_kind[next as usize] += 1;
        stats.changed += (next != *kind) as usize;
        *kind = next;
    }
    Ok(stats)
}
