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
    let input = painted(
        req.input,
        params.painted_input.as_deref(),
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
