//! STL, ASCII and binary, through `stl_io`. STL stores unindexed triangles; `stl_io`
//! merges identical vertices so the mesh comes back indexed.

use std::io::{Cursor, Write};
use std::path::Path;

use super::IoError;
use crate::cloud::TriMesh;

pub(super) fn read(path: &Path, bytes: &[u8]) -> Result<TriMesh, IoError> {
    let indexed = stl_io::read_stl(&mut Cursor::new(bytes))
        .map_err(|e| IoError::malformed(path, "STL", e))?;
    let vertices = indexed
        .vertices
        .iter()
        .map(|v| [v[0], v[1], v[2]])
        .collect();
    let faces = indexed
        .faces
        .iter()
        .map(|f| f.vertices.map(|i| i as u32))
        .collect();
    Ok(TriMesh {
        vertices,
        faces,
        ..TriMesh::default()
    })
}

pub(super) fn write(w: &mut dyn Write, mesh: &TriMesh) -> std::io::Result<()> {
    let triangles: Vec<stl_io::Triangle> = mesh
        .faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| glam::Vec3::from(mesh.vertices[i as usize]));
            let n = (b - a).cross(c - a).normalize_or_zero();
            stl_io::Triangle {
                normal: stl_io::Normal::new(n.to_array()),
                vertices: [a, b, c].map(|v| stl_io::Vertex::new(v.to_array())),
            }
        })
        .collect();
    let mut w = w;
    stl_io::write_stl(&mut w, triangles.iter())
}
