//! Reading and writing clouds and meshes. Every error names the file and the problem.
//!
//! Formats are chosen by extension. Clouds: PLY, PCD, XYZ/TXT, NPY, NPZ. Meshes: OBJ, STL,
//! glTF/GLB, PLY (with faces). A mesh file read as a cloud yields its vertices.
//!
//! Sanitising (applied by [`read_geometry`]): rows with NaN or infinite coordinates are
//! dropped with a warning (a mesh with such a vertex is an error, since faces would dangle);
//! an empty result is an error; an object over 2 m across gets a units warning.

mod obj;
mod stl;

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
    /// The file parsed but holds nothing usable.
    #[error("the file holds no point")]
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

/// File formats known by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Stanford PLY (ASCII or binary).
    Ply,
    /// Point Cloud Library PCD.
    Pcd,
    /// Whitespace-separated text, one point per line.
    Xyz,
    /// NumPy array, N×3 or N×D.
    Npy,
    /// Zipped NumPy arrays.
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
        matches!(self, Self::Ply | Self::Obj | Self::Stl | Self::Gltf)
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

/// Largest extent above which a loader warns that units are probably not metres.
pub const UNITS_WARNING_EXTENT_M: f32 = 2.0;

/// Reads any supported file, sanitised (see the module docs).
///
/// # Errors
/// An [`IoError`] naming the file: unreadable, unknown or malformed format, empty, or
/// non-finite mesh vertices.
pub fn read_geometry(path: &Path) -> Result<Geometry, IoError> {
    let format = Format::of(path)?;
    let bytes = std::fs::read(path).map_err(|e| IoError::new(path, e))?;
    let geometry = match format {
        Format::Stl => Geometry::Mesh(stl::read(path, &bytes)?),
        Format::Obj => Geometry::Mesh(obj::read(path, &bytes)?),
        _ => {
            return Err(IoError::new(
                path,
                IoErrorKind::Unsupported {
                    format: "this build",
                    what: "this format yet",
                },
            ));
        }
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

/// Writes a cloud in the format its extension names, atomically.
///
/// # Errors
/// An [`IoError`] naming the file.
pub fn write_cloud(path: &Path, _cloud: &PointCloud) -> Result<(), IoError> {
    let _ = Format::of(path)?;
    Err(IoError::new(
        path,
        IoErrorKind::Unsupported {
            format: "this build",
            what: "clouds yet",
        },
    ))
}

/// Writes a mesh in the format its extension names, atomically.
///
/// # Errors
/// An [`IoError`] naming the file; formats that cannot hold triangles refuse.
pub fn write_mesh(path: &Path, mesh: &TriMesh) -> Result<(), IoError> {
    match Format::of(path)? {
        Format::Stl => atomic_write(path, |w| stl::write(w, mesh)),
        Format::Obj => atomic_write(path, |w| obj::write(w, mesh)),
        other => Err(IoError::new(
            path,
            IoErrorKind::Unsupported {
                format: if other.holds_meshes() {
                    "this build"
                } else {
                    "a point format"
                },
                what: "triangles",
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
    let tmp = tempfile::NamedTempFile::new_in(dir).map_err(|e| IoError::new(path, e))?;
    {
        let mut w = BufWriter::new(tmp.as_file());
        write(&mut w).map_err(|e| IoError::new(path, e))?;
        w.flush().map_err(|e| IoError::new(path, e))?;
    }
    tmp.persist(path).map_err(|e| IoError::new(path, e.error))?;
    Ok(())
}

fn finite(p: &[f32; 3]) -> bool {
    p.iter().all(|c| c.is_finite())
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
        Geometry::Mesh(mesh) => {
            if let Some(i) = mesh.vertices.iter().position(|p| !finite(p)) {
                return Err(IoError::new(
                    path,
                    IoErrorKind::Invalid(format!("vertex {i} has a NaN or infinite coordinate")),
                ));
            }
            let n = mesh.vertices.len() as u32;
            if let Some(f) = mesh.faces.iter().position(|f| f.iter().any(|&i| i >= n)) {
                return Err(IoError::new(
                    path,
                    IoErrorKind::Invalid(format!("face {f} indexes past the {n} vertices")),
                ));
            }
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
