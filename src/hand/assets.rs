//! Finding bundled assets (`assets/…`) without absolute paths.
//!
//! [`find`] looks for `assets/<relative>` in these folders, first hit wins:
//! 1. `$TOSC_ASSETS` (a folder that holds what `assets/` holds), when set;
//! 2. `assets/` beside the running executable, and two and three levels up from it
//!    (`target/debug/tosc` → the crate root);
//! 3. `assets/` in the crate root this binary was built from (`CARGO_MANIFEST_DIR`, for
//!    developers and tests);
//! 4. `assets/` in the current directory.

use std::path::{Path, PathBuf};

use super::HandError;

/// The environment variable that overrides the asset folder.
pub const ASSETS_ENV: &str = "TOSC_ASSETS";

/// The candidate asset folders, in lookup order.
#[must_use]
pub fn search_dirs() -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(d) = std::env::var_os(ASSETS_ENV) {
        dirs.push(PathBuf::from(d));
    }
    if let Ok(exe) = std::env::current_exe() {
        let mut up = exe.parent().map(Path::to_path_buf);
        for _ in 0..4 {
            let Some(d) = up else { break };
            dirs.push(d.join("assets"));
            up = d.parent().map(Path::to_path_buf);
        }
    }
    dirs.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("assets"));
    dirs.push(PathBuf::from("assets"));
    dirs
}

/// The path of `assets/<relative>`, by the lookup in the module docs.
///
/// # Errors
/// [`HandError::AssetNotFound`] naming the folders searched.
pub fn find(relative: &str) -> Result<PathBuf, HandError> {
    let dirs = search_dirs();
    for d in &dirs {
        let p = d.join(relative);
        if p.exists() {
            return Ok(p);
        }
    }
    Err(HandError::AssetNotFound {
        relative: relative.to_owned(),
        searched: dirs
            .iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
    })
}
