//! glTF 2.0 (`.gltf` JSON, `.glb` binary) through the `gltf` crate.
//!
//! Reading takes every triangle primitive of every node of the default scene (else the first
//! scene, else every root node), with node transforms applied (normals by the inverse
//! transpose, winding flipped under mirroring transforms). Points, lines, strips and fans are
//! skipped with a warning. Each node (or its mesh) is a part, named by the node, else the
//! mesh, else `mesh<k>`; in a mesh of several primitives each primitive with a named material
//! is a part named by the material (as [`write`] stores parts). Images are never loaded.
//!
//! Buffers are resolved here, not with `gltf::import`: the GLB blob, `data:` URIs, and
//! relative files next to the `.gltf` (read no further than the declared length).
//! `gltf::import` would load images too, and its URI decoding panics on bad percent escapes.
//! Accessors are read here as well: the crate's reader indexes and multiplies declared
//! offsets, counts and strides unchecked.

use std::borrow::Cow;
use std::collections::HashMap;
use std::io::{Read, Write};
use std::path::{Component, Path, PathBuf};

use glam::{Mat3, Mat4, Vec3};
use gltf::accessor::{DataType, Dimensions};
use gltf::buffer::Source;
use gltf::json;
use gltf::mesh::Mode;
use gltf::{Gltf, Semantic};

use super::IoError;
use crate::cloud::TriMesh;

const FORMAT: &str = "glTF";

fn malformed(path: &Path, detail: impl ToString) -> IoError {
    IoError::malformed(path, FORMAT, detail)
}

pub(super) fn read(path: &Path, bytes: &[u8]) -> Result<TriMesh, IoError> {
    // The crate subtracts the 12-byte header from the declared length unchecked.
    if bytes.starts_with(b"glTF") {
        let declared = bytes
            .get(8..12)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
        match declared {
            Some(n) if n >= 12 => {}
            Some(n) => {
                return Err(malformed(
                    path,
                    format!("GLB header declares {n} bytes, less than the header itself"),
                ));
            }
            None => return Err(malformed(path, "the file ends inside the GLB header")),
        }
    }
    // gltf-json's validation indexes the POSITION accessor before checking it exists.
    let unchecked = Gltf::from_slice_without_validation(bytes).map_err(|e| malformed(path, e))?;
    let root = unchecked.document.as_json();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            for accessor in primitive.attributes.values() {
                if accessor.value() >= root.accessors.len() {
                    return Err(malformed(
                        path,
                        format!(
                            "mesh {m} primitive {p} uses accessor {}, but there are {}",
                            accessor.value(),
                            root.accessors.len()
                        ),
                    ));
                }
            }
        }
    }
    drop(unchecked);
    let gltf = Gltf::from_slice(bytes).map_err(|e| malformed(path, e))?;
    let buffers = load_buffers(path, &gltf)?;
    let document = &gltf.document;

    let scene = document
        .default_scene()
        .or_else(|| document.scenes().next());
    let roots: Vec<gltf::Node> = if let Some(scene) = scene {
        scene.nodes().collect()
    } else {
        let mut is_child = vec![false; document.nodes().len()];
        for node in document.nodes() {
            for child in node.children() {
                if let Some(c) = is_child.get_mut(child.index()) {
                    *c = true;
                }
            }
        }
        document
            .nodes()
            .filter(|n| !is_child.get(n.index()).copied().unwrap_or(true))
            .collect()
    };

    let input: usize = bytes.len() + buffers.iter().map(|b| b.len()).sum::<usize>();
    let mut out = Builder {
        budget: input.saturating_mul(8).saturating_add(1 << 20),
        ..Builder::default()
    };
    let mut visited = vec![false; document.nodes().len()];
    // Depth first, in document order (the stack holds siblings reversed).
    let mut stack: Vec<(gltf::Node, Mat4)> = roots
        .into_iter()
        .rev()
        .map(|n| (n, Mat4::IDENTITY))
        .collect();
    while let Some((node, parent)) = stack.pop() {
        // glTF requires a tree; a node seen twice (a cycle or shared child) is taken once.
        match visited.get_mut(node.index()) {
            Some(v) if !*v => *v = true,
            _ => continue,
        }
        let transform = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        if let Some(mesh) = node.mesh() {
            out.add_mesh(path, &buffers, &node, &mesh, transform)?;
        }
        let children: Vec<_> = node.children().collect();
        stack.extend(children.into_iter().rev().map(|c| (c, transform)));
    }
    if out.skipped > 0 {
        tracing::warn!(
            skipped = out.skipped,
            "glTF primitives that are not triangle lists skipped: {}",
            path.display()
        );
    }
    Ok(out.finish())
}

#[derive(Default)]
struct Builder {
    mesh: TriMesh,
    normals: Option<Vec<[f32; 3]>>,
    missing_normals: bool,
    parts: Vec<u32>,
    /// Vertex offset of each (node, POSITION accessor, NORMAL accessor) already copied, so
    /// primitives sharing vertices (as [`write`] stores parts) share them here too.
    copied: HashMap<(usize, usize, Option<usize>), u32>,
    skipped: usize,
    primitives: usize,
    /// Vertices and indices still allowed: node instancing could otherwise multiply a small
    /// file into gigabytes.
    budget: usize,
}

impl Builder {
    fn spend(&mut self, path: &Path, n: usize) -> Result<(), IoError> {
        self.budget = self.budget.checked_sub(n).ok_or_else(|| {
            IoError::new(
                path,
                super::IoErrorKind::Invalid(
                    "node instancing expands the meshes to more than 8 elements per input byte"
                        .into(),
                ),
            )
        })?;
        Ok(())
    }

    fn add_mesh(
        &mut self,
        path: &Path,
        buffers: &[Cow<[u8]>],
        node: &gltf::Node,
        mesh: &gltf::Mesh,
        transform: Mat4,
    ) -> Result<(), IoError> {
        let several = mesh.primitives().len() > 1;
        let base_name = node
            .name()
            .or_else(|| mesh.name())
            .map_or_else(|| format!("mesh{}", mesh.index()), str::to_owned);
        let mirrored = transform.determinant() < 0.0;
        for primitive in mesh.primitives() {
            if primitive.mode() != Mode::Triangles {
                self.skipped += 1;
                continue;
            }
            let Some(pos) = primitive.get(&Semantic::Positions) else {
                self.skipped += 1;
                continue;
            };
            let nrm = primitive.get(&Semantic::Normals);
            let key = (
                node.index(),
                pos.index(),
                nrm.as_ref().map(gltf::Accessor::index),
            );
            let offset = if let Some(&o) = self.copied.get(&key) {
                o
            } else {
                let o = self.copy_vertices(path, buffers, &pos, nrm.as_ref(), transform)?;
                self.copied.insert(key, o);
                o
            };
            let count = pos.count();
            let indices = match primitive.indices() {
                Some(a) => read_indices(path, buffers, &a)?,
                None => (0..count as u32).collect(),
            };
            self.spend(path, indices.len())?;
            if indices.len() % 3 != 0 {
                return Err(malformed(
                    path,
                    format!(
                        "mesh {} has {} triangle indices, not a multiple of 3",
                        mesh.index(),
                        indices.len()
                    ),
                ));
            }
            if let Some(&i) = indices.iter().find(|&&i| i as usize >= count) {
                return Err(malformed(
                    path,
                    format!("mesh {} indexes vertex {i} of {count}", mesh.index()),
                ));
            }
            let name = match primitive.material().name() {
                Some(m) if several => m.to_owned(),
                _ => base_name.clone(),
            };
            let part = super::attrs::part_index(&mut self.mesh.part_names, &name);
            for t in indices.chunks_exact(3) {
                let [a, b, c] = [t[0], t[1], t[2]].map(|i| i + offset);
                self.mesh
                    .faces
                    .push(if mirrored { [a, c, b] } else { [a, b, c] });
                self.parts.push(part);
            }
            self.primitives += 1;
        }
        Ok(())
    }

    /// Appends a primitive's vertices (and normals), transformed; returns their offset.
    fn copy_vertices(
        &mut self,
        path: &Path,
        buffers: &[Cow<[u8]>],
        pos: &gltf::Accessor,
        nrm: Option<&gltf::Accessor>,
        transform: Mat4,
    ) -> Result<u32, IoError> {
        let positions = read_vec3(path, buffers, pos, "POSITION")?;
        self.spend(path, positions.len())?;
        let offset = self.mesh.vertices.len() as u32;
        // The identity is skipped so untransformed data comes back bit-exact.
        let identity = transform == Mat4::IDENTITY;
        self.mesh.vertices.extend(positions.iter().map(|&p| {
            if identity {
                p
            } else {
                transform.transform_point3(Vec3::from(p)).to_array()
            }
        }));
        let Some(a) = nrm else {
            self.missing_normals = true;
            return Ok(offset);
        };
        let normals = read_vec3(path, buffers, a, "NORMAL")?;
        if normals.len() != positions.len() {
            return Err(malformed(
                path,
                format!(
                    "accessor {} holds {} normals for {} positions",
                    a.index(),
                    normals.len(),
                    positions.len()
                ),
            ));
        }
        let normal_matrix = Mat3::from_mat4(transform).inverse().transpose();
        self.normals
            .get_or_insert_with(Vec::new)
            .extend(normals.iter().map(|&n| {
                if identity {
                    n
                } else {
                    (normal_matrix * Vec3::from(n))
                        .normalize_or_zero()
                        .to_array()
                }
            }));
        Ok(offset)
    }

    fn finish(mut self) -> TriMesh {
        if self.primitives > 0
            && !self.missing_normals
            && let Some(n) = self.normals
            && n.len() == self.mesh.vertices.len()
        {
            self.mesh.normals = Some(n);
        }
        if self.mesh.part_names.len() > 1 {
            self.mesh.face_parts = Some(self.parts);
        } else {
            self.mesh.part_names.clear();
        }
        self.mesh
    }
}

/// The bytes of every buffer, at least as long as declared.
fn load_buffers<'a>(path: &Path, gltf: &'a Gltf) -> Result<Vec<Cow<'a, [u8]>>, IoError> {
    let mut out = Vec::new();
    for buffer in gltf.buffers() {
        let i = buffer.index();
        let want = buffer.length();
        let data: Cow<[u8]> = match buffer.source() {
            Source::Bin => Cow::Borrowed(gltf.blob.as_deref().ok_or_else(|| {
                malformed(
                    path,
                    format!("buffer {i} refers to a missing GLB binary chunk"),
                )
            })?),
            Source::Uri(uri) if uri.starts_with("data:") => Cow::Owned(
                gltf::buffer::Data::from_source(buffer.source(), None)
                    .map_err(|e| malformed(path, format!("buffer {i}: {e}")))?
                    .0,
            ),
            Source::Uri(uri) if uri.contains(':') => {
                return Err(malformed(
                    path,
                    format!("buffer {i}: unsupported URI {uri:?} (only data: and relative files)"),
                ));
            }
            Source::Uri(uri) => Cow::Owned(read_external(path, i, uri, want)?),
        };
        if data.len() < want {
            return Err(malformed(
                path,
                format!("buffer {i} declares {want} bytes but holds {}", data.len()),
            ));
        }
        out.push(data);
    }
    Ok(out)
}

/// A relative buffer file next to the `.gltf`, read up to its declared length.
fn read_external(path: &Path, i: usize, uri: &str, want: usize) -> Result<Vec<u8>, IoError> {
    let decoded = percent_decode(uri).ok_or_else(|| {
        malformed(
            path,
            format!("buffer {i}: bad percent escapes in URI {uri:?}"),
        )
    })?;
    let relative = PathBuf::from(&decoded);
    if relative
        .components()
        .any(|c| matches!(c, Component::RootDir | Component::Prefix(_)))
    {
        return Err(malformed(path, format!("buffer {i}: absolute URI {uri:?}")));
    }
    let dir = path.parent().unwrap_or(Path::new("."));
    let file = dir.join(relative);
    let bad = |e: std::io::Error| malformed(path, format!("buffer {i} ({}): {e}", file.display()));
    let f = std::fs::File::open(&file).map_err(bad)?;
    let len = f.metadata().map_err(bad)?.len();
    if len < want as u64 {
        return Err(malformed(
            path,
            format!(
                "buffer {i} ({}) has {len} bytes, {want} declared",
                file.display()
            ),
        ));
    }
    let mut data = Vec::with_capacity(want);
    f.take(want as u64).read_to_end(&mut data).map_err(bad)?;
    Ok(data)
}

/// `%XX` decoding of a URI path; `None` for a bad escape or non-UTF-8 result. Hand-written:
/// a dozen lines against a dependency.
fn percent_decode(s: &str) -> Option<String> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = std::str::from_utf8(b.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

/// The bytes of `count` elements of `elem` bytes, `stride` apart, checked against the view
/// and the buffer.
fn accessor_bytes<'b>(
    path: &Path,
    buffers: &'b [Cow<[u8]>],
    a: &gltf::Accessor,
    elem: usize,
) -> Result<(&'b [u8], usize, usize), IoError> {
    let i = a.index();
    if a.sparse().is_some() {
        return Err(malformed(
            path,
            format!("accessor {i} is sparse (not supported)"),
        ));
    }
    let Some(view) = a.view() else {
        return Err(malformed(path, format!("accessor {i} has no buffer view")));
    };
    let buffer = buffers
        .get(view.buffer().index())
        .ok_or_else(|| malformed(path, format!("accessor {i}: missing buffer")))?;
    let data = view
        .offset()
        .checked_add(view.length())
        .and_then(|end| buffer.get(view.offset()..end))
        .ok_or_else(|| {
            malformed(
                path,
                format!("buffer view {} runs past its buffer", view.index()),
            )
        })?;
    let stride = view.stride().unwrap_or(elem);
    if stride < elem {
        return Err(malformed(
            path,
            format!("accessor {i}: stride {stride} below its element size {elem}"),
        ));
    }
    let count = a.count();
    if count == 0 {
        return Ok((&[], stride, 0));
    }
    let end = stride
        .checked_mul(count - 1)
        .and_then(|b| b.checked_add(elem))
        .and_then(|b| b.checked_add(a.offset()));
    match end {
        Some(end) if end <= data.len() => Ok((&data[a.offset()..end], stride, count)),
        _ => Err(malformed(
            path,
            format!(
                "accessor {i} declares {count} elements, more than its {}-byte buffer view holds",
                data.len()
            ),
        )),
    }
}

fn read_vec3(
    path: &Path,
    buffers: &[Cow<[u8]>],
    a: &gltf::Accessor,
    what: &str,
) -> Result<Vec<[f32; 3]>, IoError> {
    if a.data_type() != DataType::F32 || a.dimensions() != Dimensions::Vec3 || a.normalized() {
        return Err(malformed(
            path,
            format!(
                "{what} accessor {} is {:?} {:?}, need float VEC3 (quantized meshes are not supported)",
                a.index(),
                a.data_type(),
                a.dimensions()
            ),
        ));
    }
    let (data, stride, count) = accessor_bytes(path, buffers, a, 12)?;
    let f = |b: &[u8], k: usize| f32::from_le_bytes([b[k], b[k + 1], b[k + 2], b[k + 3]]);
    Ok((0..count)
        .map(|j| {
            let e = &data[j * stride..j * stride + 12];
            [f(e, 0), f(e, 4), f(e, 8)]
        })
        .collect())
}

fn read_indices(
    path: &Path,
    buffers: &[Cow<[u8]>],
    a: &gltf::Accessor,
) -> Result<Vec<u32>, IoError> {
    let size = match a.data_type() {
        DataType::U8 => 1,
        DataType::U16 => 2,
        DataType::U32 => 4,
        other => {
            return Err(malformed(
                path,
                format!(
                    "index accessor {} is {other:?}, need unsigned integers",
                    a.index()
                ),
            ));
        }
    };
    if a.dimensions() != Dimensions::Scalar {
        return Err(malformed(
            path,
            format!("index accessor {} is not SCALAR", a.index()),
        ));
    }
    let (data, stride, count) = accessor_bytes(path, buffers, a, size)?;
    Ok((0..count)
        .map(|j| {
            let e = &data[j * stride..];
            match size {
                1 => u32::from(e[0]),
                2 => u32::from(u16::from_le_bytes([e[0], e[1]])),
                _ => u32::from_le_bytes([e[0], e[1], e[2], e[3]]),
            }
        })
        .collect())
}

/// The JSON document and binary chunk of a GLB being written.
struct GlbBuilder {
    root: json::Root,
    bin: Vec<u8>,
}

impl GlbBuilder {
    /// Appends `data` as a buffer view and an accessor of `count` elements over it.
    fn accessor(
        &mut self,
        data: &[u8],
        target: json::buffer::Target,
        count: usize,
        component: json::accessor::ComponentType,
        type_: json::accessor::Type,
        bounds: Option<([f32; 3], [f32; 3])>,
    ) -> json::Index<json::Accessor> {
        use json::validation::{Checked::Valid, USize64};
        // Every component we write is 4 bytes, so views stay 4-aligned as glTF requires.
        let offset = self.bin.len();
        self.bin.extend_from_slice(data);
        let view = self.root.push(json::buffer::View {
            buffer: json::Index::new(0),
            byte_length: USize64::from(data.len()),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            name: None,
            target: Some(Valid(target)),
            extensions: None,
            extras: json::Extras::default(),
        });
        self.root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64::from(count),
            component_type: Valid(json::accessor::GenericComponentType(component)),
            extensions: None,
            extras: json::Extras::default(),
            type_: Valid(type_),
            min: bounds.map(|b| json::Value::from(b.0.to_vec())),
            max: bounds.map(|b| json::Value::from(b.1.to_vec())),
            name: None,
            normalized: false,
            sparse: None,
        })
    }

    fn vec3(
        &mut self,
        v: &[[f32; 3]],
        bounds: Option<([f32; 3], [f32; 3])>,
    ) -> json::Index<json::Accessor> {
        let bytes: Vec<u8> = v.iter().flatten().flat_map(|x| x.to_le_bytes()).collect();
        self.accessor(
            &bytes,
            json::buffer::Target::ArrayBuffer,
            v.len(),
            json::accessor::ComponentType::F32,
            json::accessor::Type::Vec3,
            bounds,
        )
    }

    fn indices(&mut self, indices: &[u32]) -> json::Index<json::Accessor> {
        let bytes: Vec<u8> = indices.iter().flat_map(|i| i.to_le_bytes()).collect();
        self.accessor(
            &bytes,
            json::buffer::Target::ElementArrayBuffer,
            indices.len(),
            json::accessor::ComponentType::U32,
            json::accessor::Type::Scalar,
            None,
        )
    }
}

/// The faces of each part (in part order, empty parts left out), or all faces unnamed.
fn part_groups(mesh: &TriMesh) -> Vec<(Option<String>, Vec<u32>)> {
    let Some(parts) = &mesh.face_parts else {
        return vec![(None, mesh.faces.iter().flatten().copied().collect())];
    };
    let count = parts.iter().map(|&p| p as usize + 1).max().unwrap_or(0);
    let mut groups: Vec<Vec<u32>> = vec![Vec::new(); count];
    for (f, &p) in mesh.faces.iter().zip(parts) {
        groups[p as usize].extend_from_slice(f);
    }
    groups
        .into_iter()
        .enumerate()
        .filter(|(_, g)| !g.is_empty())
        .map(|(p, g)| {
            let name = mesh
                .part_names
                .get(p)
                .cloned()
                .unwrap_or_else(|| format!("part{p}"));
            (Some(name), g)
        })
        .collect()
}

/// Writes a GLB: one mesh whose primitives (one per part, each with a material named by the
/// part, or a single one) share the vertices.
pub(super) fn write(w: &mut dyn Write, mesh: &TriMesh) -> std::io::Result<()> {
    use json::validation::{Checked::Valid, USize64};

    let mut glb = GlbBuilder {
        root: json::Root::default(),
        bin: Vec::new(),
    };
    let bounds = mesh.bounds().map(|b| (b.min, b.max));
    let pos = glb.vec3(&mesh.vertices, Some(bounds.unwrap_or_default()));
    let nrm = mesh.normals.as_ref().map(|n| glb.vec3(n, None));
    let mut primitives = Vec::new();
    for (name, indices) in part_groups(mesh) {
        let indices = glb.indices(&indices);
        let material = name.map(|n| {
            glb.root.push(json::Material {
                name: Some(n),
                ..Default::default()
            })
        });
        let mut attributes = std::collections::BTreeMap::new();
        attributes.insert(Valid(json::mesh::Semantic::Positions), pos);
        if let Some(n) = nrm {
            attributes.insert(Valid(json::mesh::Semantic::Normals), n);
        }
        primitives.push(json::mesh::Primitive {
            attributes,
            extensions: None,
            extras: json::Extras::default(),
            indices: Some(indices),
            material,
            mode: Valid(json::mesh::Mode::Triangles),
            targets: None,
        });
    }
    let GlbBuilder { mut root, bin } = glb;
    let mesh_index = root.push(json::Mesh {
        extensions: None,
        extras: json::Extras::default(),
        name: Some("tosc".to_owned()),
        primitives,
        weights: None,
    });
    let node = root.push(json::Node {
        mesh: Some(mesh_index),
        ..Default::default()
    });
    let scene = root.push(json::Scene {
        extensions: None,
        extras: json::Extras::default(),
        name: None,
        nodes: vec![node],
    });
    root.scene = Some(scene);
    root.push(json::Buffer {
        byte_length: USize64::from(bin.len()),
        name: None,
        uri: None,
        extensions: None,
        extras: json::Extras::default(),
    });
    root.asset.generator = Some("tosc".to_owned());
    let json_bytes = json::serialize::to_vec(&root).map_err(std::io::Error::other)?;
    gltf::binary::Glb {
        header: gltf::binary::Header {
            magic: *b"glTF",
            version: 2,
            // Recomputed by `to_writer`.
            length: 0,
        },
        json: Cow::Owned(json_bytes),
        bin: Some(Cow::Owned(bin)),
    }
    .to_writer(w)
    .map_err(std::io::Error::other)
}
