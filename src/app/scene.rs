//! The layers of the 3D views and their GPU and Rerun copies: what the panels put results
//! into (through [`super::host::Host`]) and what the viewports draw.

use super::layer::{ColorMode, Layer};
use super::selection::{self, Depth};
use super::stream::Stream;
use super::viewport::ViewportResources;
use crate::cloud::Bounds;
use crate::cloud::io::Geometry;
use crate::geom::camera::Camera;
use crate::render::{ItemId, Legend};

/// Which 3D view draws a layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ViewId {
    /// The main view (the selection tools act here).
    #[default]
    Main,
    /// The second view, beside it with the same camera (the side-by-side candidate).
    Second,
}

impl ViewId {
    /// Both, in renderer order.
    pub const ALL: [Self; 2] = [Self::Main, Self::Second];

    /// Index of its renderer in [`ViewportResources`].
    #[must_use]
    pub fn index(self) -> usize {
        match self {
            Self::Main => 0,
            Self::Second => 1,
        }
    }
}

/// What the GPU copy of a layer needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Dirty {
    Clean,
    Colors,
    Upload,
}

/// What the Rerun copy of a layer needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(super) enum Streamed {
    Clean,
    Selection,
    All,
}

/// A layer and its GPU and Rerun state.
#[derive(Debug)]
pub(super) struct Slot {
    pub(super) layer: Layer,
    item: Option<ItemId>,
    pub(super) dirty: Dirty,
    pub(super) legend: Option<Legend>,
    /// Its Rerun entity number ([`crate::record::paths::layer`]), unique in this app.
    pub(super) id: u64,
    pub(super) streamed: Streamed,
    /// The view that draws it.
    pub(super) view: ViewId,
}

/// Visibility of one layer's points through one camera, kept for the length of a brush
/// stroke so each step only projects.
#[derive(Debug)]
pub(super) struct VisibleCache {
    pub(super) layer: usize,
    pub(super) camera: Camera,
    pub(super) depth: Depth,
    pub(super) mask: Vec<bool>,
}

/// Lines drawn in the main view beside the layers (the viewpoint camera's frustum), and
/// their renderer item.
#[derive(Debug, Default)]
pub struct Overlay {
    pub(super) lines: Option<crate::render::scene::Lines>,
    pub(super) visible: bool,
    item: Option<ItemId>,
    pub(super) dirty: bool,
}

/// Every layer, the active one, and what the renderers and Rerun still need.
#[derive(Debug, Default)]
pub struct Scene {
    pub(super) slots: Vec<Slot>,
    pub(super) active: Option<usize>,
    next_id: u64,
    removed: Vec<(ViewId, ItemId)>,
    /// Removed layers whose Rerun entities still need a clear.
    unstreamed: Vec<(u64, String)>,
    pub(super) visible_cache: Option<VisibleCache>,
    /// Point size of new layers (the app's setting, copied before each command).
    pub(super) point_size: f32,
}

impl Scene {
    /// Layers, in drawing order.
    pub fn layers(&self) -> impl Iterator<Item = &Layer> {
        self.slots.iter().map(|s| &s.layer)
    }

    /// The layer selection tools act on.
    #[must_use]
    pub fn active_layer(&self) -> Option<&Layer> {
        self.slots.get(self.active?).map(|s| &s.layer)
    }

    /// The active layer's legend, when its colouring has one.
    #[must_use]
    pub fn active_legend(&self) -> Option<&Legend> {
        self.slots.get(self.active?)?.legend.as_ref()
    }

    /// The Rerun/slot id of layer `i`.
    pub(super) fn slot_id(&self, i: usize) -> u64 {
        self.slots[i].id
    }

    fn position(&self, id: u64) -> Option<usize> {
        self.slots.iter().position(|s| s.id == id)
    }

    /// Adds a layer as a new slot (active when none is, or when `activate` and it is a
    /// cloud); returns its slot id.
    pub(super) fn push(&mut self, layer: Layer, activate: bool) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        let is_cloud = layer.selection.is_some();
        self.slots.push(Slot {
            layer,
            item: None,
            dirty: Dirty::Upload,
            legend: None,
            id,
            streamed: Streamed::All,
            view: ViewId::Main,
        });
        if self.active.is_none() || (activate && is_cloud) {
            self.active = Some(self.slots.len() - 1);
        }
        id
    }

    /// Removes layer `i` (its GPU item and Rerun entity go at the next sync).
    pub(super) fn remove(&mut self, i: usize) -> Option<Layer> {
        if i >= self.slots.len() {
            return None;
        }
        let slot = self.slots.remove(i);
        self.removed.extend(slot.item.map(|it| (slot.view, it)));
        self.unstreamed.push((slot.id, slot.layer.name.clone()));
        self.active = match self.active {
            Some(a) if a == i => (!self.slots.is_empty()).then(|| i.min(self.slots.len() - 1)),
            Some(a) if a > i => Some(a - 1),
            a => a,
        };
        self.visible_cache = None;
        Some(slot.layer)
    }

    /// Shows or hides layer `i`.
    pub(super) fn set_visible(&mut self, i: usize, visible: bool) {
        if let Some(s) = self.slots.get_mut(i) {
            s.layer.visible = visible;
            s.streamed = Streamed::All;
        }
    }

    /// Colours layer `i`.
    pub(super) fn set_color(&mut self, i: usize, mode: ColorMode) {
        if let Some(s) = self.slots.get_mut(i) {
            s.layer.color = mode;
            // Legends and mesh colours come with a rebuild; clouds just recolour.
            s.dirty = Dirty::Upload;
            s.streamed = Streamed::All;
        }
    }

    /// Sets layer `i`'s point size, screen points.
    pub(super) fn set_point_size(&mut self, i: usize, px: f32) {
        if let Some(s) = self.slots.get_mut(i) {
            s.layer.point_size = px.clamp(0.5, 64.0);
            s.dirty = Dirty::Upload;
            self.visible_cache = None;
        }
    }

    /// Multiplies the point size of the layer with slot id `id` by `factor`.
    pub(super) fn scale_point_size(&mut self, id: u64, factor: f32) {
        if let Some(k) = self.position(id) {
            let px = self.slots[k].layer.point_size * factor;
            self.set_point_size(k, px);
        }
    }

    /// Shows or hides the layer with slot id `id`.
    pub(super) fn set_visible_id(&mut self, id: u64, visible: bool) {
        if let Some(s) = self.slots.iter_mut().find(|s| s.id == id)
            && s.layer.visible != visible
        {
            s.layer.visible = visible;
            s.streamed = Streamed::All;
        }
    }

    /// Draws the layer with slot id `id` in `view`.
    pub(super) fn set_view(&mut self, id: u64, view: ViewId) {
        if let Some(s) = self.slots.iter_mut().find(|s| s.id == id)
            && s.view != view
        {
            if let Some(item) = s.item.take() {
                self.removed.push((s.view, item));
            }
            s.view = view;
            s.dirty = Dirty::Upload;
        }
    }

    /// Replaces the mesh of the layer with slot id `id`, or adds a mesh layer named `name`;
    /// the active layer stays. Returns the layer's slot id.
    pub(super) fn put_mesh(
        &mut self,
        id: Option<u64>,
        name: &str,
        mesh: crate::cloud::TriMesh,
        color: ColorMode,
    ) -> u64 {
        if let Some(k) = id.and_then(|id| self.position(id)) {
            let s = &mut self.slots[k];
            s.layer.geometry = Geometry::Mesh(mesh);
            s.layer.visible = true;
            s.dirty = Dirty::Upload;
            s.streamed = Streamed::All;
            return s.id;
        }
        let mut layer = Layer::new(
            name.to_owned(),
            Geometry::Mesh(mesh),
            self.slots.len(),
            self.point_size,
        );
        layer.color = color;
        self.push(layer, false)
    }

    /// Replaces the cloud of the layer with slot id `id` (keeping its colouring when the
    /// new cloud has the attribute it reads), or adds a layer named `name`; the active
    /// layer stays. Returns the layer's slot id.
    pub(super) fn put_cloud(
        &mut self,
        id: Option<u64>,
        name: &str,
        cloud: crate::cloud::PointCloud,
        color: ColorMode,
        visible: bool,
    ) -> u64 {
        if let Some(k) = id.and_then(|id| self.position(id)) {
            if self.visible_cache.as_ref().is_some_and(|c| c.layer == k) {
                self.visible_cache = None;
            }
            let s = &mut self.slots[k];
            let keep = match &s.layer.color {
                ColorMode::Attribute(a) => cloud.attributes.contains_key(a),
                _ => false,
            };
            if !keep {
                s.layer.color = color;
            }
            s.layer.selection = Some(selection::Selection::new(cloud.len()));
            s.layer.geometry = Geometry::Cloud(cloud);
            s.layer.visible = visible;
            s.dirty = Dirty::Upload;
            s.streamed = Streamed::All;
            return s.id;
        }
        let mut layer = Layer::new(
            name.to_owned(),
            Geometry::Cloud(cloud),
            self.slots.len(),
            self.point_size,
        );
        layer.color = color;
        layer.visible = visible;
        self.push(layer, false)
    }

    /// Bounds of the visible layers of the main view.
    #[must_use]
    pub fn bounds(&self) -> Option<Bounds> {
        self.slots
            .iter()
            .filter(|s| s.layer.visible && s.view == ViewId::Main)
            .fold(None, |acc, s| {
                crate::render::scene::union(acc, s.layer.bounds())
            })
    }

    /// Total points (clouds) and vertices (meshes) of the visible layers.
    #[must_use]
    pub fn visible_points(&self) -> usize {
        self.slots
            .iter()
            .filter(|s| s.layer.visible)
            .map(|s| s.layer.point_count())
            .sum()
    }

    /// Whether `view` draws anything.
    #[must_use]
    pub fn draws(&self, view: ViewId) -> bool {
        self.slots.iter().any(|s| s.view == view && s.layer.visible)
    }

    /// Every layer goes to Rerun again (a new viewer link or file starts empty).
    pub(super) fn restream(&mut self) {
        for s in &mut self.slots {
            s.streamed = Streamed::All;
        }
    }

    /// Logs changed layers to Rerun (when streaming or recording). Returns the errors.
    pub(super) fn sync_stream(&mut self, stream: &Stream) -> Vec<String> {
        let mut errors = Vec::new();
        if !stream.enabled() {
            return errors;
        }
        let mut logged = false;
        for (id, name) in self.unstreamed.drain(..) {
            if let Err(e) = stream.clear_layer(id, &name) {
                errors.push(format!("Rerun: {name}: {e}"));
            }
            logged = true;
        }
        for s in &mut self.slots {
            let result = match s.streamed {
                Streamed::Clean => continue,
                Streamed::Selection => stream.log_selection(s.id, &s.layer),
                Streamed::All => stream.log_layer(s.id, &s.layer),
            };
            if let Err(e) = result {
                errors.push(format!("Rerun: {}: {e}", s.layer.name));
            }
            s.streamed = Streamed::Clean;
            logged = true;
        }
        if logged {
            stream.flush_soon();
        }
        errors
    }

    /// Uploads new and changed layers to their view's renderer, removes dropped ones,
    /// applies visibility, and uploads `overlay` to the main view. Returns the errors.
    pub(super) fn sync_gpu(
        &mut self,
        render_state: Option<&eframe::egui_wgpu::RenderState>,
        ppp: f32,
        overlay: &mut Overlay,
    ) -> Vec<String> {
        let Some(rs) = render_state else {
            // No GPU: keep legends current all the same.
            for s in &mut self.slots {
                if s.dirty == Dirty::Upload {
                    s.legend = s.layer.item(ppp).ok().and_then(|(_, l)| l);
                }
                s.dirty = Dirty::Clean;
            }
            return Vec::new();
        };
        let mut guard = rs.renderer.write();
        let Some(res) = guard.callback_resources.get_mut::<ViewportResources>() else {
            return Vec::new();
        };
        for (view, id) in self.removed.drain(..) {
            res.renderers[view.index()].remove(id);
        }
        let ppp_changed = (res.pixels_per_point - ppp).abs() > f32::EPSILON;
        let mut errors = Vec::new();
        for s in &mut self.slots {
            let renderer = &mut res.renderers[s.view.index()];
            if ppp_changed && s.layer.selection.is_some() {
                s.dirty = Dirty::Upload;
            }
            if s.dirty == Dirty::Colors {
                let ok = match (s.item, s.layer.point_colors()) {
                    (Some(id), Ok(Some(colors))) => {
                        renderer.set_point_colors(&rs.queue, id, &colors)
                    }
                    _ => false,
                };
                if !ok {
                    s.dirty = Dirty::Upload;
                }
            }
            if s.dirty == Dirty::Upload {
                if let Some(id) = s.item.take() {
                    renderer.remove(id);
                }
                match s.layer.item(ppp) {
                    Ok((item, legend)) => {
                        s.item = Some(renderer.add(&rs.device, &item));
                        s.legend = legend;
                    }
                    Err(e) => {
                        errors.push(format!("cannot draw {}: {e}", s.layer.name));
                        s.layer.color = ColorMode::Solid(crate::render::color::POINTS_DEFAULT);
                        s.legend = None;
                        if let Ok((item, _)) = s.layer.item(ppp) {
                            s.item = Some(renderer.add(&rs.device, &item));
                        }
                    }
                }
            }
            s.dirty = Dirty::Clean;
            if let Some(id) = s.item {
                renderer.set_visible(id, s.layer.visible);
            }
        }
        let main = &mut res.renderers[ViewId::Main.index()];
        if overlay.dirty {
            overlay.dirty = false;
            if let Some(id) = overlay.item.take() {
                main.remove(id);
            }
            if let Some(lines) = &overlay.lines {
                let item = crate::render::Item::Lines(lines.clone());
                overlay.item = Some(main.add(&rs.device, &item));
            }
        }
        if let Some(id) = overlay.item {
            main.set_visible(id, overlay.visible);
        }
        res.pixels_per_point = ppp;
        // Draw order = upload order: items are drawn in insertion order and a re-upload
        // appends (good enough for opaque items; the app makes no translucent meshes).
        errors
    }
}
