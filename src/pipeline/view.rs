//! Stage results as clouds with named attributes, built in one place for every view of
//! them: the CLI's `-o` files, the app's layers and the Rerun logger (the task masks of
//! stage 4 on the input and the generated candidates, stage 5's transferred masks on the
//! aligned ones).

use super::{AlignOutput, InputOutput};
use crate::cloud::{Attribute, PointCloud, TASK};
use crate::generate::GenerateOutput;
use crate::regions::Regions;

/// `cloud` with the mask attribute `name` (left as it is when `mask` has another length).
#[must_use]
pub fn with_mask(mut cloud: PointCloud, name: &str, mask: &[bool]) -> PointCloud {
    if mask.len() == cloud.len() {
        cloud
            .attributes
            .insert(name.to_owned(), Attribute::Mask(mask.to_vec()));
    }
    cloud
}

/// The points of `cloud` inside its mask `name` (none when it has no such mask).
#[must_use]
pub fn masked_points(cloud: &PointCloud, name: &str) -> Vec<[f32; 3]> {
    cloud.mask(name).map_or_else(Vec::new, |m| {
        cloud
            .positions
            .iter()
            .zip(m)
            .filter(|(_, in_mask)| **in_mask)
            .map(|(p, _)| *p)
            .collect()
    })
}

/// `P_in` (stage 0) with its task mask when stage 4 has run.
#[must_use]
pub fn input_cloud(input: &InputOutput, regions: Option<&Regions>) -> PointCloud {
    match regions {
        Some(r) => with_mask(input.cloud.clone(), TASK, &r.input),
        None => input.cloud.clone(),
    }
}

/// Candidate `i` as generated (stage 3) with its own task mask when stage 4 found one.
#[must_use]
pub fn generated_cloud(
    generated: &GenerateOutput,
    regions: Option<&Regions>,
    i: usize,
) -> Option<PointCloud> {
    let c = generated.candidates.get(i)?;
    Some(
        match regions
            .and_then(|r| r.candidates.get(i))
            .and_then(Option::as_ref)
        {
            Some(m) => with_mask(c.cloud.clone(), TASK, m),
            None => c.cloud.clone(),
        },
    )
}

/// Candidate `i` aligned (stage 5) with the task mask it was aligned with.
#[must_use]
pub fn aligned_cloud(align: &AlignOutput, i: usize) -> Option<PointCloud> {
    let c = align.candidates.get(i)?;
    Some(with_mask(
        PointCloud::from_positions(c.aligned.clone()),
        TASK,
        &c.task_mask,
    ))
}
