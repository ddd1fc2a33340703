//! Wavefront OBJ through `tobj`. Groups and objects (`g`, `o`) become part labels;
//! polygons are fanned into triangles; `vn` normals are kept when every face has them;
//! materials are not loaded (a missing `.mtl` is not an error). Vertices come back in the
//! order faces first use them, per group; whitespace in part names is written as `_`.

use std::io::{BufReader, Cursor, Write};
use std::path::Path;

use super::IoError;
use crate::cloud::TriMesh;

pub(super) fn read(path: &Path, bytes: &[u8]) -> Result<TriMesh, IoError> {
    check_face_indices(path, bytes)?;
    let options = tobj::LoadOptions {
        triangulate: true,
        // One index per vertex: a position used with two normals becomes two vertices.
        single_index: true,
        ..Default::default()
    };
    let (models, _materials) =
        tobj::load_obj_buf(&mut BufReader::new(Cursor::new(bytes)), &options, |_| {
            Err(tobj::LoadError::OpenFileFailed)
        })
        .map_err(|e| IoError::malformed(path, "OBJ", e))?;
    let mut mesh = TriMesh::default();
    let mut normals = Some(Vec::new());
    let mut parts = Vec::new();
    let mut named = 0;
    for model in &models {
        let m = &model.mesh;
        if m.indices.len() % 3 != 0 || m.positions.len() % 3 != 0 {
            return Err(IoError::malformed(
                path,
                "OBJ",
                "face list is not made of triangles",
            ));
        }
        if m.indices.is_empty() {
            continue;
        }
        let offset = mesh.vertices.len() as u32;
        let count = (m.positions.len() / 3) as u32;
        if m.indices.iter().any(|&i| i >= count) {
            return Err(IoError::malformed(
                path,
                "OBJ",
                "a face indexes a missing vertex",
            ));
        }
        mesh.vertices
            .extend(m.positions.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        mesh.faces.extend(
            m.indices
                .chunks_exact(3)
                .map(|c| [c[0] + offset, c[1] + offset, c[2] + offset]),
        );
        normals = normals.filter(|_| m.normals.len() == m.positions.len());
        if let Some(n) = &mut normals {
            n.extend(m.normals.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        }
        let name = if model.name.is_empty() {
            "unnamed"
        } else {
            model.name.as_str()
        };
        let part = super::attrs::part_index(&mut mesh.part_names, name);
        parts.resize(mesh.faces.len(), part);
        named += 1;
    }
    mesh.normals = normals.filter(|n| !n.is_empty());
    if mesh.part_names.len() > 1 {
        mesh.face_parts = Some(parts);
    } else {
        // One group is not a part labelling.
        mesh.part_names.clear();
    }
    tracing::debug!(groups = named, "OBJ read: {}", path.display());
    Ok(mesh)
}

/// Refuses face indices that refer to no vertex, texture coordinate or normal defined so far.
/// `tobj` resolves them with unchecked arithmetic (`count + index` for a relative index, then
/// `index * 3`), which overflows on, say, `f 1//-15` after nine normals. Elements are counted
/// as `tobj` counts them: `v`, `vt` and `vn` lines before the face, in its line splitting.
fn check_face_indices(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    let mut counts = [0usize; 3];
    for (i, line) in bytes.split(|&b| b == b'\n').enumerate() {
        // tobj stops with an error at the first line that is not UTF-8, after using the
        // lines before it.
        let Ok(line) = std::str::from_utf8(line) else {
            break;
        };
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => counts[0] += 1,
            Some("vt") => counts[1] += 1,
            Some("vn") => counts[2] += 1,
            Some("f" | "l") => {
                for word in words {
                    for (k, index) in word.split('/').enumerate() {
                        let (Some(&n), Ok(x)) = (counts.get(k), index.parse::<isize>()) else {
                            // Empty (`v//vn`), too many parts or not a number: tobj decides.
                            continue;
                        };
                        let fits = x.unsigned_abs() <= n;
                        if x == 0 || !fits {
                            let kind = ["vertex", "texture coordinate", "normal"][k];
                            return Err(IoError::malformed(
                                path,
                                "OBJ",
                                format!(
                                    "line {}: face index {x} refers to no {kind} ({n} defined so far)",
                                    i + 1
                                ),
                            ));
                        }
                    }
                }
            }
            _ => {}
        }
    }
    Ok(())
}

pub(super) fn write(w: &mut dyn Write, mesh: &TriMesh) -> std::io::Result<()> {
    writeln!(w, "# written by tosc")?;
    // `{}` prints the shortest text that parses back to the same f32.
    for v in &mesh.vertices {
        writeln!(w, "v {} {} {}", v[0], v[1], v[2])?;
    }
    if let Some(normals) = &mesh.normals {
        for n in normals {
            writeln!(w, "vn {} {} {}", n[0], n[1], n[2])?;
        }
    }
    let mut current = None;
    for (i, f) in mesh.faces.iter().enumerate() {
        if let Some(p) = mesh.face_parts.as_ref().and_then(|parts| parts.get(i))
            && current != Some(*p)
        {
            {
                let name = mesh
                    .part_names
                    .get(*p as usize)
                    .map_or("unnamed", String::as_str);
                // A group name is the rest of one line: whitespace would split or end it.
                let name: String = name
                    .chars()
                    .map(|c| if c.is_whitespace() { '_' } else { c })
                    .collect();
                writeln!(w, "g {name}")?;
                current = Some(*p);
            }
        }
        let [a, b, c] = f.map(|i| i + 1);
        if mesh.normals.is_some() {
            writeln!(w, "f {a}//{a} {b}//{b} {c}//{c}")?;
        } else {
            writeln!(w, "f {a} {b} {c}")?;
        }
    }
    Ok(())
}
