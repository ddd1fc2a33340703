//! Rerun recordings: written through the library and through `tosc demo --rrd`, read back
//! with Rerun's own decoder (`re_log_encoding` 0.36.3, the crate the SDK encodes with) and
//! checked entity by entity; an absent viewer must not fail a command.

// The helpers below panic like the tests that call them.
#![allow(clippy::expect_used)]

use std::collections::{BTreeMap, BTreeSet};
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use re_log_encoding::DecoderApp;
use rerun::external::arrow::array::Array as _;
use rerun::log::{Chunk, LogMsg};
use tosc::cloud::PointCloud;
use tosc::geom::camera::{Camera, Intrinsics};
use tosc::geom::depth::render_mesh;
use tosc::geom::icp::{IcpParams, icp};
use tosc::geom::sampling::sample_mesh;
use tosc::geom::umeyama::Similarity;
use tosc::record::{APP_ID, Layout, Recorder, Sink, ViewerState, paths};
use tosc::render::ColorBy;
use tosc::shapes::{Category, generate};

/// What a recording holds for one entity.
#[derive(Debug, Default)]
struct Entity {
    /// Rows over all chunks.
    rows: usize,
    /// Archetypes of its components (short names, e.g. `Points3D`).
    archetypes: BTreeSet<String>,
    /// Timelines its rows carry.
    timelines: BTreeSet<String>,
    /// Instances per component (e.g. `Points3D:positions` → number of points, all rows).
    instances: BTreeMap<String, usize>,
}

#[derive(Debug, Default)]
struct Rrd {
    app_ids: BTreeSet<String>,
    /// The recording store, by entity path (without the leading `/`).
    data: BTreeMap<String, Entity>,
    /// Entities of the blueprint store.
    blueprint: BTreeSet<String>,
    blueprint_activations: usize,
}

impl Rrd {
    fn entity(&self, path: &str) -> &Entity {
        self.data.get(path).unwrap_or_else(|| {
            panic!(
                "no entity {path} in the recording; it has {:?}",
                self.data.keys().collect::<Vec<_>>()
            )
        })
    }
}

fn read_rrd(path: &Path) -> Rrd {
    let file = std::fs::File::open(path).expect("the recording exists");
    let mut rrd = Rrd::default();
    for msg in DecoderApp::decode_lazy(std::io::BufReader::new(file)) {
        let msg = msg.expect("every message decodes");
        match msg {
            LogMsg::SetStoreInfo(info) => {
                rrd.app_ids
                    .insert(info.info.store_id.application_id().to_string());
            }
            LogMsg::ArrowMsg(store, arrow) => {
                let chunk = Chunk::from_arrow_msg(&arrow).expect("a valid chunk");
                let path = chunk.entity_path().to_string();
                let path = path.trim_start_matches('/').to_owned();
                if store.kind() == rerun::StoreKind::Blueprint {
                    rrd.blueprint.insert(path);
                    continue;
                }
                let e = rrd.data.entry(path).or_default();
                e.rows += chunk.num_rows();
                e.timelines
                    .extend(chunk.timelines().keys().map(ToString::to_string));
                for column in chunk.components().0.values() {
                    if let Some(a) = column.descriptor.archetype {
                        e.archetypes.insert(a.short_name().to_owned());
                    }
                    *e.instances
                        .entry(column.descriptor.component.to_string())
                        .or_default() += column.list_array.values().len();
                }
            }
            LogMsg::BlueprintActivationCommand(_) => rrd.blueprint_activations += 1,
        }
    }
    rrd
}

fn mug_cloud(n: usize) -> (tosc::cloud::TriMesh, PointCloud) {
    let mesh = generate(Category::Mug, 3).mesh;
    let cloud = sample_mesh(&mesh, n, 7).expect("the mug samples");
    (mesh, cloud)
}

#[test]
fn library_recording_round_trips() {
    let dir = tempfile::tempdir().expect("a temp dir");
    // In a folder that does not exist yet, as the README's `--rrd out/run.rrd`.
    let file = dir.path().join("out/run.rrd");
    let (mesh, cloud) = mug_cloud(1500);
    let center = cloud.bounds().expect("points").center();
    let camera = Camera::looking_at(
        Intrinsics::default(),
        [center[0] + 0.4, center[1] + 0.2, center[2] + 0.3],
        center,
    );
    let depth = render_mesh(&mesh, &camera).expect("a depth image");
    // A moved copy aligned back: the history gives the rows of `icp_iter`.
    let moved = Similarity::from_parts(
        1.2,
        nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 0.5).matrix(),
        &nalgebra::Vector3::new(0.05, -0.02, 0.01),
    )
    .apply_all(&cloud.positions);
    let result = icp(&moved, &cloud.positions, None, &IcpParams::default()).expect("icp");
    // Rows of `icp_iter`: the point-to-point transforms, then the refinement's steps.
    let refine_steps = result
        .refinement
        .as_ref()
        .map_or(0, |r| r.history.len().saturating_sub(1));
    let steps = result.history.len() + refine_steps;
    assert!(steps >= 2, "{steps}");

    let rec = Recorder::new(APP_ID, &Sink::file(&file)).expect("a file recorder");
    assert_eq!(rec.file(), Some(file.as_path()));
    rec.send_layout(&Layout {
        candidates: 2,
        candidate_images: true,
    })
    .expect("layout");
    rec.set_stage(0, "input").expect("stage");
    rec.log_cloud(paths::INPUT, &cloud, &ColorBy::Attribute("part".into()))
        .expect("cloud by parts");
    rec.log_mesh(paths::TRUTH, &mesh, &ColorBy::Attribute("part".into()))
        .expect("mesh by parts");
    rec.set_stage(1, "viewpoint").expect("stage");
    rec.log_camera(paths::VIEWPOINT, &camera).expect("camera");
    rec.set_stage(2, "depth").expect("stage");
    rec.log_depth(paths::VIEWPOINT_DEPTH, &depth)
        .expect("depth");
    rec.log_image(&paths::candidate_image(0), 2, 2, 3, &[255; 12])
        .expect("image");
    rec.set_stage(5, "align").expect("stage");
    rec.log_alignment(0, &moved, &result, [31, 119, 180])
        .expect("alignment");
    rec.set_stage(7, "score").expect("stage");
    rec.log_scalar(&paths::candidate_plausibility(0), 0.75)
        .expect("scalar");
    let status = rec.finish();
    assert!(status.problem().is_none());

    let rrd = read_rrd(&file);
    assert_eq!(rrd.app_ids, BTreeSet::from([APP_ID.to_owned()]));

    let input = rrd.entity(paths::INPUT);
    assert!(input.archetypes.contains("Points3D"));
    assert_eq!(input.instances["Points3D:positions"], cloud.len());
    assert_eq!(input.instances["Points3D:colors"], cloud.len());
    for t in ["stage", "icp_iter", "ode_step"] {
        assert!(input.timelines.contains(t), "{t} on {:?}", input.timelines);
    }

    // Parts colour faces: three unshared corners per face.
    let truth = rrd.entity(paths::TRUTH);
    assert_eq!(
        truth.instances["Mesh3D:vertex_positions"],
        3 * mesh.faces.len()
    );
    assert_eq!(truth.instances["Mesh3D:triangle_indices"], mesh.faces.len());

    let vp = rrd.entity(paths::VIEWPOINT);
    assert!(vp.archetypes.contains("Pinhole") && vp.archetypes.contains("Transform3D"));
    let d = rrd.entity(paths::VIEWPOINT_DEPTH);
    assert!(d.archetypes.contains("DepthImage"));
    assert!(
        rrd.entity(&paths::candidate_image(0))
            .archetypes
            .contains("Image")
    );

    // One aligned cloud and one residual per ICP transform.
    let aligned = rrd.entity(&paths::candidate_aligned(0));
    assert_eq!(aligned.rows, steps);
    assert_eq!(aligned.instances["Points3D:positions"], steps * moved.len());
    assert_eq!(
        rrd.entity(&paths::candidate_icp_residual(0)).rows,
        result.residuals.len()
    );
    if refine_steps > 0 {
        assert_eq!(
            rrd.entity(&paths::candidate_icp_refine_residual(0)).rows,
            refine_steps
        );
    }
    assert_eq!(rrd.entity(&paths::candidate_plausibility(0)).rows, 1);

    // Five stages: five state changes and five log lines.
    assert_eq!(rrd.entity(paths::STAGE).rows, 5);
    assert!(rrd.entity(paths::STAGE).archetypes.contains("StateChange"));
    assert_eq!(rrd.entity(paths::LOG).rows, 5);

    // The layout travels with the data: two blueprints (the default and the 2-candidate
    // one), each activated.
    assert!(rrd.blueprint.contains("viewport"), "{:?}", rrd.blueprint);
    assert!(rrd.blueprint.iter().any(|p| p.starts_with("view/")));
    assert!(rrd.blueprint.iter().any(|p| p.starts_with("container/")));
    assert_eq!(rrd.blueprint_activations, 2);
}

#[test]
fn finished_stages_are_on_disk_before_the_end() {
    let dir = tempfile::tempdir().expect("a temp dir");
    let file = dir.path().join("partial.rrd");
    let (_, cloud) = mug_cloud(500);
    let rec = Recorder::new(APP_ID, &Sink::file(&file)).expect("a file recorder");
    rec.set_stage(0, "input").expect("stage");
    rec.log_cloud(paths::INPUT, &cloud, &ColorBy::Rgb)
        .expect("cloud");
    // Moving on flushes stage 0: what a crash from here on would leave behind.
    rec.set_stage(1, "viewpoint").expect("stage");
    // Until finished, the recording is beside its name: nothing half-written under it.
    let part = dir.path().join("partial.rrd.part");
    assert!(!file.exists());
    let midway = read_rrd(&part);
    assert_eq!(
        midway.entity(paths::INPUT).instances["Points3D:positions"],
        500
    );
    let status = rec.finish();
    assert_eq!(status.file_error, None);
    assert!(!part.exists());
    let done = read_rrd(&file);
    assert_eq!(done.entity(paths::STAGE).rows, 2);
}

fn tosc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tosc"))
}

fn asset(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets/objects")
        .join(name)
}

/// The `rerun` CLI: `RERUN_BIN` (scripts/test.sh installs `rerun-sdk==0.36.3` and sets
/// it) or `rerun` on `PATH`. Missing, the viewer tests fail rather than pass unchecked.
fn rerun_cli() -> PathBuf {
    if let Some(p) = std::env::var_os("RERUN_BIN") {
        return PathBuf::from(p);
    }
    std::env::var_os("PATH")
        .and_then(|path| {
            std::env::split_paths(&path)
                .map(|d| d.join("rerun"))
                .find(|p| p.is_file())
        })
        .expect(
            "no `rerun` viewer: run the tests through scripts/test.sh, or pip install \
             rerun-sdk==0.36.3 and set RERUN_BIN",
        )
}

#[test]
fn demo_records_every_stage() {
    let dir = tempfile::tempdir().expect("a temp dir");
    let file = dir.path().join("demo.rrd");
    let out = tosc()
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["--json", "demo", "-o"])
        .arg(dir.path().join("out"))
        .arg("--rrd")
        .arg(&file)
        .output()
        .expect("tosc runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    let rrd = read_rrd(&file);

    let partial = report["partial_points"].as_u64().expect("a count") as usize;
    let visible = report["viewpoint_visible"].as_u64().expect("a count") as usize;
    let iterations = report["icp_iterations"].as_u64().expect("a count") as usize;
    assert_eq!(
        rrd.entity(paths::INPUT).instances["Points3D:positions"],
        partial
    );
    assert_eq!(
        rrd.entity(paths::INPUT_VISIBLE).instances["Points3D:positions"],
        visible
    );
    assert!(rrd.entity(paths::TRUTH).archetypes.contains("Mesh3D"));
    assert!(rrd.entity(paths::VIEWPOINT).archetypes.contains("Pinhole"));
    assert!(
        rrd.entity(paths::VIEWPOINT_DEPTH)
            .archetypes
            .contains("DepthImage")
    );
    assert!(
        rrd.entity(&paths::scan_camera(0))
            .archetypes
            .contains("Pinhole")
    );
    assert_eq!(rrd.entity(&paths::candidate_generated(0)).rows, 1);
    // The ICP history: the start plus one row per full-resolution iteration and
    // refinement step (the report's count also has the probe's iterations, not logged).
    let rows = rrd.entity(&paths::candidate_aligned(0)).rows;
    assert!(
        rows >= 2 && rows <= iterations + 1,
        "{rows} rows, {iterations} iterations"
    );
    assert!(
        rrd.entity(&paths::candidate_aligned(0))
            .timelines
            .contains("icp_iter")
    );
    for m in [
        "aligned/cd_l2",
        "aligned/fscore",
        "partial/cd_l2",
        "rotation_error_deg",
    ] {
        assert_eq!(rrd.entity(&paths::metric(m)).rows, 1, "{m}");
    }
    // input, viewpoint, depth, generate, align, evaluate.
    assert_eq!(rrd.entity(paths::STAGE).rows, 6);
    assert!(rrd.blueprint.contains("viewport"));

    // Cross-check with the viewer's own reader.
    {
        let rerun = rerun_cli();
        let verify = Command::new(&rerun)
            .args(["rrd", "verify"])
            .arg(&file)
            .env("RERUN_ANALYTICS", "0")
            .output()
            .expect("rerun runs");
        assert!(
            verify.status.success(),
            "rerun rrd verify: {}",
            String::from_utf8_lossy(&verify.stderr)
        );
    }
}

/// A port with no listener: bound, then released.
fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("a free port");
    l.local_addr().expect("an address").port()
}

#[test]
fn absent_viewer_is_a_warning_not_an_error() {
    let url = format!("rerun+http://127.0.0.1:{}/proxy", free_port());
    let dir = tempfile::tempdir().expect("a temp dir");
    let file = dir.path().join("also.rrd");
    let out = tosc()
        .args(["--json", "viewpoint"])
        .arg(asset("pybullet_mug.obj"))
        .args(["--mesh-samples", "2000", "--connect", &url, "--rrd"])
        .arg(&file)
        .output()
        .expect("tosc runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert!(v["visible"].as_u64().expect("a count") > 0);
    assert!(stderr.contains("no Rerun viewer answered"), "{stderr}");
    assert!(stderr.contains(&url), "{stderr}");
    // The file got everything the viewer did not.
    let rrd = read_rrd(&file);
    assert!(rrd.entity(paths::VIEWPOINT).archetypes.contains("Pinhole"));
}

#[test]
fn absent_viewer_status_is_polled_and_logging_goes_on() {
    let url = format!("rerun+http://127.0.0.1:{}/proxy", free_port());
    let rec = Recorder::new(APP_ID, &Sink::connect(&url)).expect("connecting never fails");
    let (_, cloud) = mug_cloud(300);
    rec.log_cloud(paths::INPUT, &cloud, &ColorBy::Rgb)
        .expect("held for the viewer");
    let first = rec.status();
    let viewer = first.viewer.as_ref().expect("a viewer link");
    assert_eq!(viewer.url, url);
    assert!(
        matches!(
            viewer.state,
            ViewerState::Connecting | ViewerState::Unreachable
        ),
        "{:?}",
        viewer.state
    );
    // Wait out the grace period (polling, as the app would).
    while rec.status().viewer.expect("a link").state == ViewerState::Connecting {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let status = rec.status();
    assert_eq!(
        status.viewer.as_ref().expect("a link").state,
        ViewerState::Unreachable
    );
    assert!(status.problem().expect("a problem to show").contains(&url));
    // Logging and flushing still work (and do not wait for the viewer).
    for stage in 1..4 {
        rec.set_stage(stage, "more").expect("stage");
        rec.log_cloud(paths::INPUT, &cloud, &ColorBy::Rgb)
            .expect("dropped quietly");
    }
    rec.flush().expect("nothing to wait for");
    let end = rec.finish();
    assert!(end.viewer.expect("a link").dropped_messages > 0);
}

/// A gRPC server (the `rerun` viewer's) that goes away mid-stream is reported and logging
/// goes on.
#[test]
fn viewer_that_goes_away_is_reported() {
    let bin = rerun_cli();
    let port = free_port();
    // pip's `rerun` is a Python launcher that runs the real binary as a child: give them a
    // process group of their own so both can be stopped.
    let mut server = Command::new(bin)
        .args(["--serve-grpc", "--bind", "127.0.0.1", "--port"])
        .arg(port.to_string())
        .env("RERUN_ANALYTICS", "0")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .process_group(0)
        .spawn()
        .expect("rerun starts");
    let stop = |server: &mut std::process::Child| {
        let group = format!("-{}", server.id());
        let _ = Command::new("kill").args(["-KILL", "--", &group]).status();
        let _ = server.wait();
    };
    // Wait (bounded) for the server to listen.
    let addr = std::net::SocketAddr::from(([127, 0, 0, 1], port));
    let listening = (0..100).any(|_| {
        std::thread::sleep(std::time::Duration::from_millis(100));
        std::net::TcpStream::connect(addr).is_ok()
    });
    if !listening {
        stop(&mut server);
        panic!("rerun --serve-grpc did not listen on {port}");
    }
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let rec = Recorder::new(APP_ID, &Sink::connect(&url)).expect("a recorder");
    let (_, cloud) = mug_cloud(300);
    let state = || rec.status().viewer.expect("a link").state;
    rec.log_cloud(paths::INPUT, &cloud, &ColorBy::Rgb)
        .expect("logged");
    let connected = (0..100).any(|_| {
        std::thread::sleep(std::time::Duration::from_millis(50));
        state() == ViewerState::Connected
    });
    assert!(connected, "{:?}", state());
    rec.flush().expect("flushed");
    stop(&mut server);
    // Keep logging until the client notices (bounded: 100 rounds).
    for i in 0..100 {
        if matches!(state(), ViewerState::Disconnected { .. }) {
            break;
        }
        rec.set_stage(i, "more").expect("stage");
        rec.log_cloud(paths::INPUT, &cloud, &ColorBy::Rgb)
            .expect("logging goes on");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let status = rec.status();
    assert!(
        matches!(
            status.viewer.as_ref().expect("a link").state,
            ViewerState::Disconnected { .. }
        ),
        "{status:?}"
    );
    assert!(status.problem().expect("a problem").contains("went away"));
}

#[test]
fn run_records_every_stage() {
    let dir = tempfile::tempdir().expect("a temp dir");
    // In a folder that does not exist yet, as the README's `--rrd out/run.rrd`.
    let file = dir.path().join("out/run.rrd");
    let out = tosc()
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "--json",
            "run",
            "assets/samples/pybullet_mug_partial.ply",
            "--category",
            "mug",
            "--task",
            "pour water from the mug",
            "--scales",
            "0.3,0.9",
            "--rrd",
        ])
        .arg(&file)
        .output()
        .expect("tosc runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    let rrd = read_rrd(&file);
    assert!(rrd.app_ids.contains(APP_ID));
    let points = |e: &str| rrd.entity(e).instances["Points3D:positions"];
    let input = report["input_points"].as_u64().expect("a count") as usize;
    assert_eq!(points(paths::INPUT), input);
    let task = report["task_points_input"].as_u64().expect("a count") as usize;
    assert_eq!(points(paths::INPUT_TASK), task);
    assert!(points(paths::INPUT_VISIBLE) > 0 && points(paths::INPUT_VISIBLE) < input);
    assert!(rrd.entity(paths::VIEWPOINT).archetypes.contains("Pinhole"));
    assert!(
        rrd.entity(paths::VIEWPOINT_DEPTH)
            .archetypes
            .contains("DepthImage")
    );
    let candidates = report["candidates"].as_array().expect("candidates");
    assert_eq!(candidates.len(), 2);
    for (i, c) in candidates.iter().enumerate() {
        let generated = c["generated_points"].as_u64().expect("a count") as usize;
        assert_eq!(points(&paths::candidate_generated(i)), generated);
        // One aligned cloud per ICP step, all of the generated shape's points.
        let aligned = rrd.entity(&paths::candidate_aligned(i));
        assert!(aligned.rows >= 2, "{}", aligned.rows);
        assert!(aligned.timelines.contains("icp_iter"));
        assert_eq!(
            aligned.instances["Points3D:positions"],
            aligned.rows * generated
        );
        assert_eq!(
            points(&paths::candidate_task(i)),
            c["task_points_generated"].as_u64().expect("a count") as usize
        );
        assert_eq!(points(&paths::candidate_fused(i)), 2048);
        assert_eq!(rrd.entity(&paths::candidate_plausibility(i)).rows, 1);
    }
    assert_eq!(points(paths::RESTORED), 2048);
    // Stages 0–8: one state change each, on the `stage` timeline.
    assert_eq!(rrd.entity(paths::STAGE).rows, 9);
    assert!(rrd.entity(paths::STAGE).timelines.contains("stage"));
    // The layout was sent again with the two candidates.
    assert_eq!(rrd.blueprint_activations, 2);
}

#[test]
fn app_records_its_layers_and_selection() {
    use tosc::app::{AppState, Command, InspectorApp};
    use tosc::cloud::io::Geometry;

    let dir = tempfile::tempdir().expect("a temp dir");
    let file = dir.path().join("app.rrd");
    let (mesh, cloud) = mug_cloud(600);
    // No GPU: the app's logic without a window.
    let mut app = InspectorApp::new(AppState::default(), None);
    app.add_geometry("mug cloud.ply".into(), Geometry::Cloud(cloud));
    app.add_geometry("mug.obj".into(), Geometry::Mesh(mesh));
    app.push(Command::RecordTo(file.clone()));
    app.apply_commands(true);
    assert_eq!(app.recording().1, Some(file.as_path()));
    // Select every point (the active layer is the cloud), then drop the mesh.
    app.push(Command::InvertSelection);
    app.push(Command::RemoveLayer(1));
    app.apply_commands(true);
    app.push(Command::StopRecording);
    app.apply_commands(true);
    assert_eq!(app.recording().1, None);
    app.close_recordings();

    let rrd = read_rrd(&file);
    let cloud_entity = paths::layer(0, "mug cloud.ply");
    assert_eq!(cloud_entity, "world/layers/0_mug_cloud.ply");
    assert_eq!(
        rrd.entity(&cloud_entity).instances["Points3D:positions"],
        600
    );
    // The selection: empty when the recording started, then every point.
    let sel = rrd.entity(&paths::layer_selection(0, "mug cloud.ply"));
    assert_eq!(sel.rows, 2);
    assert_eq!(sel.instances["Points3D:positions"], 600);
    // The mesh was logged, then cleared when its layer was removed.
    let mesh_entity = rrd.entity(&paths::layer(1, "mug.obj"));
    assert!(mesh_entity.archetypes.contains("Mesh3D"));
    assert!(
        mesh_entity.archetypes.contains("Clear"),
        "{:?}",
        mesh_entity.archetypes
    );
}

#[test]
fn app_streaming_to_an_absent_viewer_is_reported_and_the_app_goes_on() {
    use tosc::app::{AppState, Command, InspectorApp, Level};
    use tosc::cloud::io::Geometry;

    let state = AppState {
        rerun_url: format!("rerun+http://127.0.0.1:{}/proxy", free_port()),
        ..AppState::default()
    };
    let mut app = InspectorApp::new(state, None);
    app.add_geometry("a.ply".into(), Geometry::Cloud(mug_cloud(200).1));
    app.push(Command::SetStreaming(true));
    app.apply_commands(true);
    assert!(app.recording().0.is_some());
    // The link gives up on an absent viewer after its grace period; the app keeps
    // working meanwhile and says so once.
    let start = std::time::Instant::now();
    while start.elapsed() < std::time::Duration::from_secs(20)
        && !app.log().iter().any(|e| e.level == Level::Warn)
    {
        app.push(Command::InvertSelection);
        app.apply_commands(true);
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
    let warnings: Vec<_> = app
        .log()
        .iter()
        .filter(|e| e.level == Level::Warn)
        .collect();
    assert_eq!(warnings.len(), 1, "{:?}", app.log());
    assert!(
        warnings[0].text.contains("no Rerun viewer"),
        "{}",
        warnings[0].text
    );
    app.push(Command::SetStreaming(false));
    app.apply_commands(true);
    assert!(app.recording().0.is_none());
    app.close_recordings();
}
