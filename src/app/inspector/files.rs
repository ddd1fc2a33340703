//! Dialogs, loading, saving and screenshots, each on a job.

use std::path::{Path, PathBuf};

use super::{InspectorApp, file_name, stem};
use crate::app::command::Command;
use crate::app::jobs::{DialogPurpose, Outcome};
use crate::app::log::{Level, LogEntry};
use crate::app::scene::ViewId;
use crate::cloud::io::Geometry;
use crate::render::{CameraSpec, Edl, OrbitCamera};

impl InspectorApp {
    pub(super) fn dialog(&mut self, purpose: DialogPurpose) {
        // rfd's dialogs block the calling thread, so they run on a worker; the choice
        // comes back as an outcome like any job's.
        let start_dir = self
            .state
            .recent
            .first()
            .and_then(|p| p.parent())
            .map(Path::to_path_buf);
        let stem = self
            .active_layer()
            .map_or_else(|| "view".to_owned(), |l| stem(&l.name));
        self.jobs.spawn("file dialog".to_owned(), move || {
            let mut d = rfd::FileDialog::new();
            if let Some(dir) = start_dir {
                d = d.set_directory(dir);
            }
            let paths = match purpose {
                DialogPurpose::Open => d
                    .add_filter(
                        "clouds and meshes",
                        &[
                            "ply", "pcd", "xyz", "txt", "pts", "npy", "npz", "obj", "stl", "gltf",
                            "glb",
                        ],
                    )
                    .pick_files()
                    .unwrap_or_default(),
                DialogPurpose::Screenshot => d
                    .add_filter("PNG", &["png"])
                    .set_file_name(format!("{stem}.png"))
                    .save_file()
                    .into_iter()
                    .collect(),
                DialogPurpose::SaveView => d
                    .add_filter("camera JSON", &["json"])
                    .set_file_name(format!("{stem}.view.json"))
                    .save_file()
                    .into_iter()
                    .collect(),
                DialogPurpose::LoadView => d
                    .add_filter("camera JSON", &["json"])
                    .pick_file()
                    .into_iter()
                    .collect(),
                DialogPurpose::SaveCloud => d
                    .add_filter("clouds", &["ply", "pcd", "npz"])
                    .set_file_name(format!("{stem}.selection.ply"))
                    .save_file()
                    .into_iter()
                    .collect(),
                DialogPurpose::Record => d
                    .add_filter("Rerun recording", &["rrd"])
                    .set_file_name(format!("{stem}.rrd"))
                    .save_file()
                    .into_iter()
                    .collect(),
                DialogPurpose::SaveSession => d
                    .add_filter("session JSON", &["json"])
                    .set_file_name(format!("{stem}.session.json"))
                    .save_file()
                    .into_iter()
                    .collect(),
                DialogPurpose::OpenBatch => d.pick_folder().into_iter().collect(),
                DialogPurpose::GraspModel => d
                    .add_filter("FlowGrasp encoder ONNX", &["onnx"])
                    .pick_file()
                    .into_iter()
                    .collect(),
            };
            Outcome::Picked { purpose, paths }
        });
    }

    pub(super) fn open(&mut self, path: PathBuf) {
        let name = file_name(&path);
        self.jobs.spawn(format!("loading {name}"), move || {
            let result = crate::cloud::io::read_geometry(&path);
            Outcome::Loaded {
                path,
                from_disk: true,
                result,
            }
        });
    }

    pub(super) fn sample(&mut self, i: usize) {
        let Some(slot) = self.scene.slots.get(i) else {
            return;
        };
        let Geometry::Mesh(mesh) = &slot.layer.geometry else {
            self.note(
                Level::Warn,
                format!("{} is already a cloud", slot.layer.name),
            );
            return;
        };
        let mesh = mesh.clone();
        let n = self.state.sample_points.max(1);
        let name = format!("{} ({n} pts)", stem(&slot.layer.name));
        self.jobs
            .spawn(format!("sampling {name}"), move || Outcome::Sampled {
                name,
                result: crate::geom::sampling::sample_mesh(&mesh, n, 0).map_err(|e| e.to_string()),
            });
    }

    pub(super) fn load_view(&mut self, path: &Path) {
        let about = file_name(path);
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) => {
                self.note(
                    Level::Error,
                    format!("cannot read the view {}: {e}", path.display()),
                );
                return;
            }
        };
        match CameraSpec::from_json(&text) {
            Ok(CameraSpec::Orbit(o)) => self.camera = o,
            Ok(CameraSpec::Preset(p)) => self.apply(Command::Preset(p)),
            Ok(CameraSpec::Pinhole(cam)) => {
                let eye = glam::Vec3::from(cam.pose.position);
                let d = self.scene.bounds().map_or(1.0, |b| {
                    (glam::Vec3::from(b.center()) - eye).length().max(1e-3)
                });
                self.camera = OrbitCamera::from_camera(&cam, d);
            }
            Err(e) => {
                self.note(Level::Error, format!("cannot use the view {about}: {e}"));
                return;
            }
        }
        self.note(Level::Info, format!("loaded the view {about}"));
    }

    pub(super) fn save_cloud(&mut self, path: PathBuf) {
        let Some(i) = self.scene.active else {
            self.note(Level::Warn, "no cloud to save".to_owned());
            return;
        };
        let slot = &mut self.scene.slots[i];
        slot.layer.store_selection();
        let Geometry::Cloud(cloud) = &slot.layer.geometry else {
            let name = slot.layer.name.clone();
            self.note(
                Level::Warn,
                format!("{name} is a mesh; sample it into a cloud to save a selection"),
            );
            return;
        };
        let cloud = cloud.clone();
        self.jobs
            .spawn(format!("saving {}", file_name(&path)), move || {
                let result =
                    crate::cloud::io::write_cloud(&path, &cloud).map_err(|e| e.to_string());
                Outcome::Saved {
                    what: "cloud",
                    path,
                    result,
                }
            });
    }

    pub(super) fn screenshot(&mut self, path: PathBuf) {
        let mut items = Vec::new();
        // The main view, as drawn (the second view's layers are not in it).
        let main = |s: &&crate::app::scene::Slot| s.layer.visible && s.view == ViewId::Main;
        for s in self.scene.slots.iter().filter(main) {
            match s.layer.item(self.pixels_per_point) {
                Ok((item, _)) => items.push(item),
                Err(e) => self.log.push(LogEntry {
                    level: Level::Warn,
                    text: format!("screenshot without {}: {e}", s.layer.name),
                }),
            }
        }
        let (w, h) = self.viewport_px;
        let camera = self.camera.to_camera(w.max(1), h.max(1));
        let edl = self.state.edl.then(Edl::default);
        self.jobs
            .spawn(format!("screenshot {}", file_name(&path)), move || {
                let result = (|| -> Result<(), String> {
                    let mut off = crate::render::Offscreen::new().map_err(|e| e.to_string())?;
                    for item in &items {
                        off.add(item);
                    }
                    let mut view = crate::render::View::new(camera);
                    view.edl = edl;
                    let image = off.render(&view).map_err(|e| e.to_string())?;
                    image.write_png(&path).map_err(|e| e.to_string())
                })();
                Outcome::Saved {
                    what: "screenshot",
                    path,
                    result,
                }
            });
    }
}
