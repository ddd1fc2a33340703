//! Painted regions: the app's selection tools save a `Mask` attribute ("selection" by
//! default) on the cloud they paint, or the session stores painted indices. The input must
//! have a mask; a candidate without one gets the input's, transferred at alignment.

use super::{Regions, RegionsError, RegionsParams, RegionsRequest, mask_from_indices};
use crate::cloud::PointCloud;

/// The painted masks.
///
/// # Errors
/// [`RegionsError::NoMask`] when the input has none; [`RegionsError::BadMask`] for painted
/// indices past a cloud's end or a mask attribute of the wrong length.
pub fn detect(params: &RegionsParams, req: &RegionsRequest<'_>) -> Result<Regions, RegionsError> {
    let from_source = match (&params.painted_input, &params.painted_source) {
        (None, Some(source)) => Some(through_stage_0(source, req.source_indices)),
        _ => None,
    };
    let input = painted(
        req.input,
        params.painted_input.as_deref().or(from_source.as_deref()),
        &params.attribute,
        "the input",
    )?
    .ok_or_else(|| RegionsError::NoMask {
        what: "the input".into(),
        hint: format!(
            "paint a selection, or give the input cloud a mask attribute {:?}",
            params.attribute
        ),
    })?;
    let candidates = req
        .generated
        .candidates
        .iter()
        .enumerate()
        .map(|(i, c)| {
            painted(
                &c.cloud,
                params.painted_candidates.get(&i).map(Vec::as_slice),
                &params.attribute,
                &format!("candidate {i}"),
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Regions {
        parts: Vec::new(),
        intent: None,
        fallback: false,
        input,
        candidates,
    })
}

/// Indices into `P_in` of the points whose source (`source_indices`, stage 0's) is painted:
/// a source point resampled twice is painted twice, one never picked not at all.
fn through_stage_0(painted_source: &[u32], source_indices: &[u32]) -> Vec<u32> {
    let painted: std::collections::BTreeSet<u32> = painted_source.iter().copied().collect();
    source_indices
        .iter()
        .enumerate()
        .filter(|(_, s)| painted.contains(s))
        .map(|(k, _)| k as u32)
        .collect()
}

fn painted(
    cloud: &PointCloud,
    indices: Option<&[u32]>,
    attribute: &str,
    what: &str,
) -> Result<Option<Vec<bool>>, RegionsError> {
    if let Some(ix) = indices {
        return mask_from_indices(ix, cloud.len(), what).map(Some);
    }
    match cloud.mask(attribute) {
        Some(m) if m.len() == cloud.len() => Ok(Some(m.to_vec())),
        Some(m) => Err(RegionsError::BadMask {
            path: what.into(),
            detail: format!(
                "mask {attribute:?} has {} entries for {} points",
                m.len(),
                cloud.len()
            ),
        }),
        None => Ok(None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::sampling::resample_indices;

    fn indices(n: usize, points: usize, seed: u64) -> Vec<u32> {
        resample_indices(n, points, seed)
            .unwrap()
            .into_iter()
            .map(|i| i as u32)
            .collect()
    }

    #[test]
    fn painted_selection_maps_through_the_input_resampling() {
        // Same size: the resampling is the identity.
        assert_eq!(through_stage_0(&[0, 2], &indices(4, 4, 0)), vec![0, 2]);
        // Down-sampling: a point of P_in is painted when its source point is.
        let painted: Vec<u32> = (0..100).filter(|i| i % 3 == 0).collect();
        let picks = resample_indices(100, 30, 5).unwrap();
        let got = through_stage_0(&painted, &indices(100, 30, 5));
        let want: Vec<u32> = (0..30)
            .filter(|&k| picks[k].is_multiple_of(3))
            .map(|k| k as u32)
            .collect();
        assert_eq!(got, want);
    }
}
