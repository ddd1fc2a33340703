//! Wavefront OBJ through `tobj`. Groups and objects (`g`, `o`) become part labels;
//! materials are not loaded (a missing `.mtl` is not an error).

use std::io::{BufReader, Cursor, Write};
use std::path::Path;

use super::IoError;
use crate::cloud::TriMesh;

pub(super) fn read(path: &Path, bytes: &[u8]) -> Result<TriMesh, IoError> {
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    let (models, _materials) =
        tobj::load_obj_buf(&mut BufReader::new(Cursor::new(bytes)), &options, |_| {
            Err(tobj::LoadError::OpenFileFailed)
        })
        .map_err(|e| IoError::malformed(path, "OBJ", e))?;
    let mut mesh = TriMesh::default();
    for model in &models {
        let m = &model.mesh;
        if m.indices.len() % 3 != 0 || m.positions.len() % 3 != 0 {
            return Err(IoError::malformed(
                path,
                "OBJ",
                "face list is not made of triangles",
            ));
        }
        let part = TriMesh {
            vertices: m
                .positions
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect(),
            faces: m
                .indices
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect(),
            ..TriMesh::default()
        };
        let n = part.vertices.len() as u32;
        if part.faces.iter().flatten().any(|&i| i >= n) {
            return Err(IoError::malformed(
                path,
                "OBJ",
                "a face indexes a missing vertex",
            ));
        }
        let name = if model.name.is_empty() {
            "unnamed"
        } else {
            model.name.as_str()
        };
        mesh.append_part(&part, name);
    }
    if models.len() <= 1 {
        // One unnamed group is not a part labelling.
        mesh.face_parts = None;
        mesh.part_names.clear();
    }
    Ok(mesh)
}

pub(super) fn write(w: &mut dyn Write, mesh: &TriMesh) -> std::io::Result<()> {
    writeln!(w, "# written by tosc")?;
    for v in &mesh.vertices {
        writeln!(w, "v {} {} {}", v[0], v[1], v[2])?;
    }
    let mut current = None;
    for (i, f) in mesh.faces.iter().enumerate() {
        if let Some(parts) = &mesh.face_parts {
            let p = parts[i];
            if current != Some(p) {
                let name = mesh
                    .part_names
                    .get(p as usize)
                    .map_or("unnamed", String::as_str);
                writeln!(w, "g {name}")?;
                current = Some(p);
            }
        }
        writeln!(w, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1)?;
    }
    Ok(())
}
