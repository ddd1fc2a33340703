//! STL, ASCII and binary, through `stl_io`. STL stores unindexed triangles; `stl_io`
//! merges identical vertices so the mesh comes back indexed.
//!
//! The encoding is decided here rather than by `stl_io`'s probe (which calls anything that
//! starts with `solid ` ASCII): a file whose size is exactly 84 + 50 × the declared triangle
//! count is binary, even when its header starts with `solid` as some exporters write.
//! A binary header declaring more triangles than the file holds is refused before reading.

use std::borrow::Cow;
use std::io::{Cursor, Write};
use std::path::Path;

use super::IoError;
use crate::cloud::TriMesh;

const FORMAT: &str = "STL";
const HEADER: usize = 84;
const TRIANGLE: u64 = 50;

pub(super) fn read(path: &Path, bytes: &[u8]) -> Result<TriMesh, IoError> {
    let declared = bytes
        .get(80..HEADER)
        .map(|b| u64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])));
    let binary_size = declared.map(|n| HEADER as u64 + TRIANGLE * n);
    let exact_binary = binary_size == Some(bytes.len() as u64);
    let solid = bytes.starts_with(b"solid");

    let data: Cow<[u8]> = if exact_binary && solid {
        // Hide the `solid` from stl_io's probe.
        let mut copy = bytes.to_vec();
        copy[0] = b'_';
        Cow::Owned(copy)
    } else if solid && !exact_binary {
        // ASCII. stl_io wants `solid ` with a space; `solid` alone ends the line in files
        // without a name.
        if bytes.get(5).is_some_and(|&c| c == b'\n' || c == b'\r') {
            let mut copy = b"solid ".to_vec();
            copy.extend_from_slice(&bytes[5..]);
            Cow::Owned(copy)
        } else {
            Cow::Borrowed(bytes)
        }
    } else {
        match (declared, binary_size) {
            (Some(n), Some(need)) if need > bytes.len() as u64 => {
                return Err(IoError::malformed(
                    path,
                    FORMAT,
                    format!(
                        "binary header declares {n} triangles ({need} bytes) but the file has {} bytes (truncated?)",
                        bytes.len()
                    ),
                ));
            }
            (None, _) | (_, None) => {
                return Err(IoError::malformed(
                    path,
                    FORMAT,
                    format!(
                        "{} bytes: too short for a binary STL header and not ASCII (no \"solid\")",
                        bytes.len()
                    ),
                ));
            }
            _ => Cow::Borrowed(bytes),
        }
    };
    let indexed = match stl_io::read_stl(&mut Cursor::new(&data[..])) {
        Ok(m) => m,
        // A binary file with a `solid` header and trailing bytes looks ASCII: try binary
        // when the body is not text.
        Err(ascii_error)
            if solid
                && binary_size.is_some_and(|b| b <= bytes.len() as u64)
                && bytes[HEADER.min(bytes.len())..]
                    .iter()
                    .any(|&b| !(b.is_ascii_graphic() || b.is_ascii_whitespace())) =>
        {
            let mut copy = bytes.to_vec();
            copy[0] = b'_';
            stl_io::read_stl(&mut Cursor::new(&copy[..]))
                .map_err(|_| IoError::malformed(path, FORMAT, ascii_error))?
        }
        Err(e) => return Err(IoError::malformed(path, FORMAT, e)),
    };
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
