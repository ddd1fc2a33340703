//! Reading and writing clouds and meshes. Every error names the file and the problem.
//!
//! Formats are chosen by extension. What each keeps:
//!
//! | format | reads | writes |
//! |---|---|---|
//! | PLY (`.ply`) | ASCII, binary LE/BE; positions, normals, colours, every other vertex property (float → scalar, integer → label, `mask`/`*_mask`/`selected` → mask), faces (polygons fanned) with a `part`/`label` face property | binary LE (or ASCII, [`WriteOptions`]); all of the cloud, label/mask kinds and names in `comment tosc-…` lines; meshes with normals and parts |
//! | PCD (`.pcd`) | ASCII, binary, `binary_compressed`; `x y z`, `normal_*`, packed `rgb`/`rgba`, other single-value fields (float → scalar, integer → label/mask) | binary (or ASCII); all of the cloud, names in `# tosc-…` header comments |
//! | XYZ (`.xyz .txt .pts`) | numbers per line (whitespace or commas); 3 columns xyz, 6 xyz+normals, others xyz + `col3…` scalars | xyz (+ normals) |
//! | NPY (`.npy`) | f32/f64 N×D (D ≥ 3): xyz + `col3…` scalars | f32 N×3 positions |
//! | NPZ (`.npz`) | positions, normals, colours, 1-D attributes, faces (keys below) | all of the cloud, or a mesh (points, normals, faces, parts) |
//! | OBJ (`.obj`) | `v`/`vn`/`f`, polygons fanned, groups/objects → parts; materials ignored | vertices, normals, faces, parts as groups |
//! | STL (`.stl`) | ASCII and binary (even with a `solid` header) | binary |
//! | glTF (`.gltf .glb`) | triangle primitives of the default scene, node transforms applied; nodes/meshes (or the materials of a multi-primitive mesh) → parts | GLB: one mesh, one primitive per part |
//!
//! NPZ arrays: positions from the first key of `points`, `positions`, `xyz`, `pc` present,
//! else the first 2-D float array with at least 3 columns, in archive order; `normals` (float N×3),
//! `colors` (uint8 N×3 or float 0..1), `faces` (integer M×3, makes a mesh) and `face_parts`
//! (integer M); every other 1-D array of length N becomes an attribute (bool → mask, integer →
//! label, float → scalar), with label names from a string array `<name>__names`.
//!
//! Sanitising (applied by [`parse_geometry`] and so [`read_geometry`]): rows with NaN or
//! infinite coordinates are dropped with a warning (a mesh with such a vertex is an error,
//! since faces would dangle); an empty result is an error; an object over 2 m across gets a
//! units warning.
//!
//! Robustness: every size a header declares is checked against the bytes that follow before
//! anything is allocated for it, so a hostile or truncated file is a clean
//! [`IoErrorKind::Malformed`], never a panic or a huge allocation (the parsers are fuzzed:
//! `fuzz/`). Compressed data is bounded by its format's best ratio (LZF 88×; NPZ entries
//! 1100×, deflate's), node instancing in glTF by 8 vertices or indices per input byte.

mod attrs;
mod gltf_io;
pub mod mask;
mod npy;
mod obj;
mod pcd;
mod ply;
pub mod png;
mod stl;
mod xyz;

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::cloud::{Bounds, PointCloud, TriMesh};

/// A file that could not be read or written, and why.
#[derive(Debug, thiserror::Error)]
#[error("{kind}: {}", path.display())]
pub struct IoError {
    /// The file concerned.
    pub path: PathBuf,
    /// What went wrong.
    pub kind: IoErrorKind,
}

/// What went wrong with a file.
#[derive(Debug, thiserror::Error)]
pub enum IoErrorKind {
    /// The operating system refused (missing file, permissions, disk full).
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// The extension names no supported format.
    #[error(
        "unknown file extension {0:?} (expected ply, pcd, xyz, txt, npy, npz, obj, stl, gltf or glb)"
    )]
    UnknownFormat(String),
    /// The bytes do not follow the format.
    #[error("malformed {format} file: {detail}")]
    Malformed {
        /// Format name.
        format: &'static str,
        /// What is wrong, as precisely as the parser knows.
        detail: String,
    },
    /// The file parsed but holds nothing usable (or there is nothing to write).
    #[error("no point: the file or cloud is empty")]
    Empty,
    /// The content is well-formed but unusable (non-finite mesh vertices, bad indices,
    /// absurd sizes).
    #[error("{0}")]
    Invalid(String),
    /// The format cannot hold what was asked of it.
    #[error("{format} cannot hold {what}")]
    Unsupported {
        /// Format name.
        format: &'static str,
        /// What it cannot hold.
        what: &'static str,
    },
}

impl IoError {
    /// An error for `path`.
    pub fn new(path: &Path, kind: impl Into<IoErrorKind>) -> Self {
        Self {
            path: path.to_path_buf(),
            kind: kind.into(),
        }
    }

    #[allow(clippy::needless_pass_by_value)] // callers pass errors and `format!` results
    pub(crate) fn malformed(path: &Path, format: &'static str, detail: impl ToString) -> Self {
        Self::new(
            path,
            IoErrorKind::Malformed {
                format,
                detail: detail.to_string(),
            },
        )
    }
}

/// One numeric array of an NPY or NPZ file (see [`read_arrays`]).
#[derive(Debug, Clone)]
pub struct NumArray {
    /// The NPZ key (empty for an NPY file).
    pub name: String,
    /// The array's shape.
    pub shape: Vec<usize>,
    /// The values in C (row-major) order; integers and booleans converted to f64.
    pub values: Vec<f64>,
}

/// Reads the numeric arrays of an `.npz` archive, or the one array of an `.npy` file
/// (string arrays are skipped), with the same header checks and decompression bounds as
/// [`read_geometry`].
///
/// # Errors
/// The file cannot be read, or is not a well-formed NPY/NPZ.
pub fn read_arrays(path: &Path) -> Result<Vec<NumArray>, IoError> {
    let bytes = std::fs::read(path).map_err(|e| IoError::new(path, e))?;
    let npz = matches!(Format::of(path), Ok(Format::Npz));
    npy::read_numeric(path, &bytes, npz)
}

/// File formats known by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Stanford PLY (ASCII or binary).
    Ply,
    /// Point Cloud Library PCD.
    Pcd,
    /// Text, one point per line (numbers separated by whitespace or commas).
    Xyz,
    /// `NumPy` array, N×3 or N×D.
    Npy,
    /// Zipped `NumPy` arrays.
    Npz,
    /// Wavefront OBJ.
    Obj,
    /// STL (ASCII or binary).
    Stl,
    /// glTF 2.0, JSON or binary.
    Gltf,
}

impl Format {
    /// The format of `path`, by extension.
    ///
    /// # Errors
    /// [`IoErrorKind::UnknownFormat`] for an unknown extension.
    pub fn of(path: &Path) -> Result<Self, IoError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .unwrap_or_default();
        Ok(match ext.as_str() {
            "ply" => Self::Ply,
            "pcd" => Self::Pcd,
            "xyz" | "txt" | "pts" => Self::Xyz,
            "npy" => Self::Npy,
            "npz" => Self::Npz,
            "obj" => Self::Obj,
            "stl" => Self::Stl,
            "gltf" | "glb" => Self::Gltf,
            _ => return Err(IoError::new(path, IoErrorKind::UnknownFormat(ext))),
        })
    }

    /// Whether files of this format can hold triangles.
    #[must_use]
    pub fn holds_meshes(self) -> bool {
        matches!(
            self,
            Self::Ply | Self::Obj | Self::Stl | Self::Gltf | Self::Npz
        )
    }

    /// The format's usual name, for messages.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Ply => "PLY",
            Self::Pcd => "PCD",
            Self::Xyz => "XYZ",
            Self::Npy => "NPY",
            Self::Npz => "NPZ",
            Self::Obj => "OBJ",
            Self::Stl => "STL",
            Self::Gltf => "glTF",
        }
    }
}

/// What a file held.
#[derive(Debug, Clone, PartialEq)]
pub enum Geometry {
    /// Points only.
    Cloud(PointCloud),
    /// Triangles.
    Mesh(TriMesh),
}

impl Geometry {
    /// Bounds of the points or vertices.
    #[must_use]
    pub fn bounds(&self) -> Option<Bounds> {
        match self {
            Self::Cloud(c) => c.bounds(),
            Self::Mesh(m) => m.bounds(),
        }
    }

    /// Multiplies every coordinate by `k`.
    pub fn scale(&mut self, k: f32) {
        match self {
            Self::Cloud(c) => c.scale(k),
            Self::Mesh(m) => m.scale(k),
        }
    }

    /// The points: the cloud, or the mesh's vertices (with their normals).
    #[must_use]
    pub fn into_cloud(self) -> PointCloud {
        match self {
            Self::Cloud(c) => c,
            Self::Mesh(m) => PointCloud {
                positions: m.vertices,
                normals: m.normals,
                ..PointCloud::default()
            },
        }
    }
}

/// Most columns a text row or an N×D array may have. Each extra column becomes an attribute
/// (a name, a vector and a map entry, ~100 bytes), so a one-row file of a million numbers
/// would otherwise take 50× its size.
const MAX_COLUMNS: usize = 4096;

/// Largest extent above which a loader warns that units are probably not metres.
pub const UNITS_WARNING_EXTENT_M: f32 = 2.0;

/// How [`write_cloud_with`] and [`write_mesh_with`] encode formats that have both a text
/// and a binary form.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WriteOptions {
    /// Text instead of binary for PLY and PCD. Binary (little endian) is the default: it is
    /// smaller, faster and holds NaN exactly; ASCII PLY cannot hold NaN or infinities (the
    /// write is refused). Other formats have a single encoding and ignore this.
    pub ascii: bool,
}

impl WriteOptions {
    /// Options asking for text PLY and PCD.
    #[must_use]
    pub fn ascii() -> Self {
        Self { ascii: true }
    }
}

/// Reads any supported file, sanitised (see the module docs).
///
/// # Errors
/// An [`IoError`] naming the file: unreadable, unknown or malformed format, empty, or
/// non-finite mesh vertices.
pub fn read_geometry(path: &Path) -> Result<Geometry, IoError> {
    let format = Format::of(path)?;
    let bytes = std::fs::read(path).map_err(|e| IoError::new(path, e))?;
    parse_geometry(path, format, &bytes)
}

/// Parses the bytes of a file in `format`, sanitised (see the module docs), without touching
/// the disk, except for a `.gltf` file's external buffers, which are read relative to
/// `path_for_messages`'s folder. `path_for_messages` names the file in errors.
///
/// # Errors
/// As [`read_geometry`].
pub fn parse_geometry(
    path_for_messages: &Path,
    format: Format,
    bytes: &[u8],
) -> Result<Geometry, IoError> {
    let path = path_for_messages;
    if bytes.is_empty() {
        return Err(IoError::new(path, IoErrorKind::Empty));
    }
    let geometry = match format {
        Format::Ply => ply::read(path, bytes)?,
        Format::Pcd => Geometry::Cloud(pcd::read(path, bytes)?),
        Format::Xyz => Geometry::Cloud(xyz::read(path, bytes)?),
        Format::Npy => Geometry::Cloud(npy::read_npy(path, bytes)?),
        Format::Npz => npy::read_npz(path, bytes)?,
        Format::Obj => Geometry::Mesh(obj::read(path, bytes)?),
        Format::Stl => Geometry::Mesh(stl::read(path, bytes)?),
        Format::Gltf => Geometry::Mesh(gltf_io::read(path, bytes)?),
    };
    sanitize(path, geometry)
}

/// Reads a cloud (a mesh file gives its vertices).
///
/// # Errors
/// As [`read_geometry`].
pub fn read_cloud(path: &Path) -> Result<PointCloud, IoError> {
    read_geometry(path).map(Geometry::into_cloud)
}

/// Reads a mesh.
///
/// # Errors
/// As [`read_geometry`], and [`IoErrorKind::Invalid`] when the file holds no triangles.
pub fn read_mesh(path: &Path) -> Result<TriMesh, IoError> {
    match read_geometry(path)? {
        Geometry::Mesh(m) => Ok(m),
        Geometry::Cloud(_) => Err(IoError::new(
            path,
            IoErrorKind::Invalid("the file holds points but no triangles".into()),
        )),
    }
}

/// Writes a cloud in the format its extension names, atomically, binary where the format
/// has a choice (see [`write_cloud_with`]).
///
/// # Errors
/// An [`IoError`] naming the file.
pub fn write_cloud(path: &Path, cloud: &PointCloud) -> Result<(), IoError> {
    write_cloud_with(path, cloud, &WriteOptions::default())
}

/// Writes a cloud in the format its extension names, atomically. PLY, PCD and NPZ keep
/// everything; XYZ keeps positions and normals; NPY positions only. Mesh-only formats
/// (OBJ, STL, glTF) refuse.
///
/// # Errors
/// An [`IoError`] naming the file: an empty cloud, attribute lengths that differ from the
/// point count, attribute names the format cannot hold, or a refused write.
pub fn write_cloud_with(
    path: &Path,
    cloud: &PointCloud,
    options: &WriteOptions,
) -> Result<(), IoError> {
    let format = Format::of(path)?;
    check_cloud(path, cloud)?;
    match format {
        Format::Ply => {
            ply::check_cloud(path, cloud, options.ascii)?;
            atomic_write(path, |w| ply::write_cloud(w, cloud, options.ascii))
        }
        Format::Pcd => {
            pcd::check(path, cloud)?;
            atomic_write(path, |w| pcd::write(w, cloud, options.ascii))
        }
        Format::Xyz => atomic_write(path, |w| xyz::write(w, cloud)),
        Format::Npy => atomic_write(path, |w| npy::write_npy(w, cloud)),
        Format::Npz => {
            npy::check_cloud(path, cloud)?;
            atomic_write(path, |w| npy::write_npz_cloud(w, cloud))
        }
        Format::Obj | Format::Stl | Format::Gltf => Err(IoError::new(
            path,
            IoErrorKind::Unsupported {
                format: format.name(),
                what: "a point cloud (it stores triangles; write PLY, PCD, NPZ or XYZ)",
            },
        )),
    }
}

/// Writes a mesh in the format its extension names, atomically, binary where the format
/// has a choice.
///
/// # Errors
/// An [`IoError`] naming the file; formats that cannot hold triangles refuse.
pub fn write_mesh(path: &Path, mesh: &TriMesh) -> Result<(), IoError> {
    write_mesh_with(path, mesh, &WriteOptions::default())
}

/// Writes a mesh in the format its extension names, atomically. PLY, OBJ, NPZ and GLB keep
/// vertices, normals, faces and parts; STL keeps the triangles only. Point formats (PCD,
/// XYZ, NPY) refuse.
///
/// # Errors
/// An [`IoError`] naming the file: an empty mesh, faces that index missing vertices,
/// normal or part lists of the wrong length, or a refused write.
pub fn write_mesh_with(path: &Path, mesh: &TriMesh, options: &WriteOptions) -> Result<(), IoError> {
    let format = Format::of(path)?;
    check_mesh(path, mesh)?;
    match format {
        Format::Ply => {
            ply::check_mesh(path, mesh, options.ascii)?;
            atomic_write(path, |w| ply::write_mesh(w, mesh, options.ascii))
        }
        Format::Stl => atomic_write(path, |w| stl::write(w, mesh)),
        Format::Obj => atomic_write(path, |w| obj::write(w, mesh)),
        Format::Gltf => atomic_write(path, |w| gltf_io::write(w, mesh)),
        Format::Npz => atomic_write(path, |w| npy::write_npz_mesh(w, mesh)),
        Format::Pcd | Format::Xyz | Format::Npy => Err(IoError::new(
            path,
            IoErrorKind::Unsupported {
                format: format.name(),
                what: "triangles (it is a point format; write PLY, OBJ, STL, GLB or NPZ)",
            },
        )),
    }
}

/// Writes through a temporary file in the same folder, renamed into place on success, so
/// a failed write never leaves a half-written file under `path`.
///
/// # Errors
/// An [`IoError`] naming `path`.
pub fn atomic_write(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), IoError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut builder = tempfile::Builder::new();
    builder.prefix(".tosc-").suffix(".tmp");
    // Temporary files are private (0600) by default; the result is an ordinary file that
    // other users and tools may read, like one written by `File::create` under umask 022.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt as _;
        builder.permissions(std::fs::Permissions::from_mode(0o644));
    }
    let tmp = builder
        .tempfile_in(dir)
        .map_err(|e| IoError::new(path, e))?;
    {
        let mut w = BufWriter::new(tmp.as_file());
        write(&mut w).map_err(|e| IoError::new(path, e))?;
        w.flush().map_err(|e| IoError::new(path, e))?;
    }
    tmp.persist(path).map_err(|e| IoError::new(path, e.error))?;
    Ok(())
}

/// One warning for a mesh with many degenerate faces (a repeated vertex or zero area) or
/// non-manifold edges (shared by more than two faces): both read and sample fine (a
/// zero-area face gets no samples), but inside tests, as the grasp metrics make them, may
/// misjudge near such edges.
fn warn_topology(path: &Path, mesh: &TriMesh) {
    let v = |i: u32| glam::Vec3::from(mesh.vertices[i as usize]).as_dvec3();
    let degenerate = mesh
        .faces
        .iter()
        .filter(|&&[a, b, c]| {
            a == b || b == c || a == c || (v(b) - v(a)).cross(v(c) - v(a)).length_squared() == 0.0
        })
        .count();
    let mut uses: std::collections::HashMap<(u32, u32), u32> =
        std::collections::HashMap::with_capacity(mesh.faces.len() * 3 / 2);
    for &[a, b, c] in &mesh.faces {
        for (p, q) in [(a, b), (b, c), (c, a)] {
            if p != q {
                *uses.entry((p.min(q), p.max(q))).or_default() += 1;
            }
        }
    }
    let non_manifold = uses.values().filter(|&&n| n > 2).count();
    // Real meshes have a few of each, which the metrics shrug off (YCB's scans: 0.04 %
    // of edges; robosuite's bottle: 3 %): only more than one face or edge in twenty is
    // worth the user's attention.
    let (faces, edges) = (mesh.faces.len(), uses.len());
    if degenerate * 20 > faces || non_manifold * 20 > edges {
        tracing::warn!(
            "{degenerate} of {} faces are degenerate (zero area) and {non_manifold} edges are \
             shared by more than two faces; sampling skips the former, inside tests (the grasp \
             metrics') may misjudge near the latter: {}",
            mesh.faces.len(),
            path.display()
        );
    } else if degenerate > 0 || non_manifold > 0 {
        tracing::debug!(
            "{degenerate} degenerate faces, {non_manifold} non-manifold edges: {}",
            path.display()
        );
    }
}

fn finite(p: &[f32; 3]) -> bool {
    p.iter().all(|c| c.is_finite())
}

/// Refuses to write what could not be read back: an empty cloud, or per-point data whose
/// length differs from the point count.
fn check_cloud(path: &Path, cloud: &PointCloud) -> Result<(), IoError> {
    let n = cloud.len();
    if n == 0 {
        return Err(IoError::new(path, IoErrorKind::Empty));
    }
    let invalid = |what: String| Err(IoError::new(path, IoErrorKind::Invalid(what)));
    if let Some(normals) = &cloud.normals
        && normals.len() != n
    {
        return invalid(format!("{} normals for {n} points", normals.len()));
    }
    if let Some(colors) = &cloud.colors
        && colors.len() != n
    {
        return invalid(format!("{} colours for {n} points", colors.len()));
    }
    for (name, a) in &cloud.attributes {
        if a.len() != n {
            return invalid(format!(
                "attribute {name:?} has {} values for {n} points",
                a.len()
            ));
        }
    }
    Ok(())
}

/// Refuses to write a mesh that is empty or inconsistent.
fn check_mesh(path: &Path, mesh: &TriMesh) -> Result<(), IoError> {
    let n = mesh.vertices.len();
    if n == 0 {
        return Err(IoError::new(path, IoErrorKind::Empty));
    }
    let invalid = |what: String| Err(IoError::new(path, IoErrorKind::Invalid(what)));
    if mesh.faces.is_empty() {
        return invalid("the mesh has no triangle".into());
    }
    if let Some(f) = mesh
        .faces
        .iter()
        .position(|f| f.iter().any(|&i| i as usize >= n))
    {
        return invalid(format!("face {f} indexes past the {n} vertices"));
    }
    if let Some(normals) = &mesh.normals
        && normals.len() != n
    {
        return invalid(format!("{} normals for {n} vertices", normals.len()));
    }
    if let Some(parts) = &mesh.face_parts
        && parts.len() != mesh.faces.len()
    {
        return invalid(format!(
            "{} face parts for {} faces",
            parts.len(),
            mesh.faces.len()
        ));
    }
    Ok(())
}

/// Checks that a header's claim of `count` items of at least `each` bytes fits in the
/// `available` bytes that follow, before anything is allocated for them.
fn ensure_fits(
    path: &Path,
    format: &'static str,
    what: &str,
    count: u64,
    each: u64,
    available: usize,
) -> Result<(), IoError> {
    match count.checked_mul(each) {
        Some(need) if need <= available as u64 => Ok(()),
        need => Err(IoError::malformed(
            path,
            format,
            format!(
                "the header declares {count} {what} needing at least {} bytes, but only {available} bytes follow",
                need.map_or_else(|| "2^64".to_owned(), |n| n.to_string())
            ),
        )),
    }
}

fn sanitize(path: &Path, geometry: Geometry) -> Result<Geometry, IoError> {
    let geometry = match geometry {
        Geometry::Cloud(cloud) => {
            let keep: Vec<usize> = (0..cloud.len())
                .filter(|&i| finite(&cloud.positions[i]))
                .collect();
            if keep.len() < cloud.len() {
                tracing::warn!(
                    dropped = cloud.len() - keep.len(),
                    "dropped points with NaN or infinite coordinates: {}",
                    path.display()
                );
                Geometry::Cloud(cloud.select(&keep))
            } else {
                Geometry::Cloud(cloud)
            }
        }
        Geometry::Mesh(mut mesh) => {
            if let Some(i) = mesh.vertices.iter().position(|p| !finite(p)) {
                return Err(IoError::new(
                    path,
                    IoErrorKind::Invalid(format!("vertex {i} has a NaN or infinite coordinate")),
                ));
            }
            let n = mesh.vertices.len() as u64;
            if let Some(f) = mesh
                .faces
                .iter()
                .position(|f| f.iter().any(|&i| u64::from(i) >= n))
            {
                return Err(IoError::new(
                    path,
                    IoErrorKind::Invalid(format!("face {f} indexes past the {n} vertices")),
                ));
            }
            attrs::complete_part_names(&mut mesh);
            warn_topology(path, &mesh);
            Geometry::Mesh(mesh)
        }
    };
    let Some(bounds) = geometry.bounds() else {
        return Err(IoError::new(path, IoErrorKind::Empty));
    };
    let e = bounds.extent();
    let largest = e[0].max(e[1]).max(e[2]);
    if largest > UNITS_WARNING_EXTENT_M {
        tracing::warn!(
            "object is {largest:.3} units across: probably centimetres or millimetres, not metres (use --scale): {}",
            path.display()
        );
    }
    Ok(geometry)
}
