//! The cases of a batch: found in a folder of scans with sidecars, read from a manifest
//! (JSON Lines or CSV), found in the reference implementation's per-sample
//! OakInk-PartialPC tree, or made from a benchmark (virtual scans, [`super::bench`]).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::BatchError;
use crate::cloud::io::Format;

/// One case: a partial cloud and what the pipeline and the flags need to know about it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseSpec {
    /// Unique within the batch, and a folder name (`cases/ID/`).
    pub id: String,
    /// The partial cloud.
    pub input: PathBuf,
    /// Category prompt C; a case without one (and no `--category`) fails with that reason.
    pub category: Option<String>,
    /// Task text G.
    #[serde(default)]
    pub task: String,
    /// Where the sensor was, in the cloud's frame (informs the prior's fit).
    #[serde(default)]
    pub sensor: Option<[f32; 3]>,
    /// Gravity's up in the cloud's frame, when known (the upside-down flag's truth).
    #[serde(default)]
    pub up: Option<[f32; 3]>,
    /// The object's mesh: grasps are measured against it; the ground truth when `truth` is
    /// not given.
    #[serde(default)]
    pub object: Option<PathBuf>,
    /// The complete surface (a cloud, or a mesh that is sampled): the completion figures'
    /// ground truth.
    #[serde(default)]
    pub truth: Option<PathBuf>,
    /// What the sample is: "file", "virtual scan of …", "OakInk-PartialPC sample".
    #[serde(default)]
    pub origin: String,
    /// Another method's grasps on this case (the reference's `sample_qpos`, converted by
    /// `scripts/convert_reference_grasps.py`; any file [`crate::hand::GraspFile`] reads),
    /// measured beside ours on the same object.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_grasps: Option<PathBuf>,
    /// The key the reference's sampler files this case's grasps under
    /// (`{cat}-{intent}-{oid}`, OakInk-PartialPC samples only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_key: Option<String>,
}

/// The fields a sidecar (`SCAN.json` beside `SCAN.ply`) or a manifest row may give; paths
/// relative to the sidecar's or manifest's folder.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct Fields {
    #[serde(default)]
    id: Option<String>,
    #[serde(default)]
    input: Option<PathBuf>,
    #[serde(default)]
    category: Option<String>,
    #[serde(default)]
    task: Option<String>,
    /// `[x, y, z]`, `"x,y,z"`, or a camera JSON file (`camera.pose.position`).
    #[serde(default)]
    sensor: Option<serde_json::Value>,
    /// `[x, y, z]`, `"x,y,z"` or an axis name (`y`, `-z`).
    #[serde(default)]
    up: Option<serde_json::Value>,
    #[serde(default)]
    object: Option<PathBuf>,
    #[serde(default)]
    truth: Option<PathBuf>,
    #[serde(default)]
    origin: Option<String>,
    #[serde(default)]
    reference_grasps: Option<PathBuf>,
}

/// Formats of partial clouds a folder is searched for.
fn is_scan(path: &Path) -> bool {
    Format::of(path).is_ok()
}

/// The cases of `inputs`: folders (scans with optional sidecars, or an OakInk-PartialPC
/// tree), manifests (`.jsonl`, `.csv`) and single scans. Ids are made unique.
///
/// # Errors
/// [`BatchError::Input`] naming the input that cannot be read as any of these (a case
/// whose own files are bad is not an error here: it fails when it runs).
pub fn collect(inputs: &[PathBuf]) -> Result<Vec<CaseSpec>, BatchError> {
    let mut cases = Vec::new();
    for input in inputs {
        let ext = input
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        if input.is_dir() {
            let mut oakink = Vec::new();
            find_named(input, "partial_point_cloud.ply", 4, &mut oakink);
            if oakink.is_empty() {
                cases.extend(scan_dir(input)?);
            } else {
                oakink.sort();
                for p in oakink {
                    cases.push(oakink_case(&p)?);
                }
            }
        } else if ext.as_deref() == Some("jsonl") {
            cases.extend(manifest_jsonl(input)?);
        } else if ext.as_deref() == Some("csv") {
            cases.extend(manifest_csv(input)?);
        } else if input.is_file() && is_scan(input) {
            cases.push(scan_case(input)?);
        } else {
            return Err(BatchError::Input {
                path: input.clone(),
                detail: "neither a folder, a manifest (.jsonl, .csv) nor a scan in a format \
                         tosc reads"
                    .into(),
            });
        }
    }
    unique_ids(&mut cases);
    Ok(cases)
}

fn find_named(dir: &Path, name: &str, depth: usize, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.filter_map(Result::ok) {
        let p = e.path();
        if p.is_dir() && depth > 0 {
            find_named(&p, name, depth - 1, out);
        } else if p.file_name().is_some_and(|n| n == name) {
            out.push(p);
        }
    }
}

/// A folder of scans: every file in a format tosc reads, except those a sidecar names as
/// an object or a truth, each with `STEM.json` beside it when there is one.
fn scan_dir(dir: &Path) -> Result<Vec<CaseSpec>, BatchError> {
    let io = |e: std::io::Error| BatchError::Input {
        path: dir.to_path_buf(),
        detail: e.to_string(),
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io)?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    let mut cases = Vec::new();
    for f in files.iter().filter(|p| is_scan(p)) {
        cases.push(scan_case(f)?);
    }
    // Files that are some case's object or truth are not cases themselves.
    let named: BTreeSet<PathBuf> = cases
        .iter()
        .flat_map(|c| [c.object.clone(), c.truth.clone()])
        .flatten()
        .map(|p| p.canonicalize().unwrap_or(p))
        .collect();
    cases.retain(|c| {
        let p = c.input.canonicalize().unwrap_or_else(|_| c.input.clone());
        !named.contains(&p)
    });
    if cases.is_empty() {
        return Err(BatchError::Input {
            path: dir.to_path_buf(),
            detail: "holds no scan in a format tosc reads".into(),
        });
    }
    Ok(cases)
}

/// One scan and its sidecar, when there is one.
fn scan_case(path: &Path) -> Result<CaseSpec, BatchError> {
    let sidecar = path.with_extension("json");
    let fields = if sidecar.is_file() {
        let text = std::fs::read_to_string(&sidecar).map_err(|e| BatchError::Input {
            path: sidecar.clone(),
            detail: e.to_string(),
        })?;
        serde_json::from_str::<Fields>(&text).map_err(|e| BatchError::Input {
            path: sidecar.clone(),
            detail: format!("not a case sidecar: {e}"),
        })?
    } else {
        Fields::default()
    };
    let base = path.parent().unwrap_or(Path::new("."));
    let mut fields = fields;
    fields.input = Some(path.to_path_buf());
    spec(fields, base, &sidecar, "file")
}

fn manifest_jsonl(path: &Path) -> Result<Vec<CaseSpec>, BatchError> {
    let text = std::fs::read_to_string(path).map_err(|e| BatchError::Input {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })?;
    let base = path.parent().unwrap_or(Path::new("."));
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let fields: Fields = serde_json::from_str(line).map_err(|e| BatchError::Input {
            path: path.to_path_buf(),
            detail: format!("line {}: {e}", i + 1),
        })?;
        out.push(spec(fields, base, path, "file").map_err(|e| at_line(e, i + 1))?);
    }
    Ok(out)
}

/// A CSV row: every field optional text, `sensor` and `up` as `x y z` or `x;y;z`.
#[derive(Debug, Deserialize)]
struct CsvRow {
    #[serde(default)]
    id: Option<String>,
    input: Option<PathBuf>,
    #[serde(default)]
    category: Option<String>,
    #[serde(default)]
    task: Option<String>,
    #[serde(default)]
    sensor: Option<String>,
    #[serde(default)]
    up: Option<String>,
    #[serde(default)]
    object: Option<PathBuf>,
    #[serde(default)]
    truth: Option<PathBuf>,
    #[serde(default)]
    origin: Option<String>,
    #[serde(default)]
    reference_grasps: Option<PathBuf>,
}

fn manifest_csv(path: &Path) -> Result<Vec<CaseSpec>, BatchError> {
    let err = |detail: String| BatchError::Input {
        path: path.to_path_buf(),
        detail,
    };
    let mut reader = csv::Reader::from_path(path).map_err(|e| err(e.to_string()))?;
    let base = path.parent().unwrap_or(Path::new("."));
    let mut out = Vec::new();
    for (i, row) in reader.deserialize::<CsvRow>().enumerate() {
        let row = row.map_err(|e| err(format!("row {}: {e}", i + 1)))?;
        let text = |s: Option<String>| {
            s.filter(|t| !t.trim().is_empty())
                .map(|t| serde_json::Value::String(t.replace([' ', ';'], ",")))
        };
        let nonempty = |p: Option<PathBuf>| p.filter(|p| !p.as_os_str().is_empty());
        let fields = Fields {
            id: row.id.filter(|s| !s.is_empty()),
            input: nonempty(row.input),
            category: row.category.filter(|s| !s.is_empty()),
            task: row.task,
            sensor: text(row.sensor),
            up: text(row.up),
            object: nonempty(row.object),
            truth: nonempty(row.truth),
            origin: row.origin.filter(|s| !s.is_empty()),
            reference_grasps: nonempty(row.reference_grasps),
        };
        out.push(spec(fields, base, path, "file").map_err(|e| at_line(e, i + 2))?);
    }
    Ok(out)
}

fn at_line(e: BatchError, line: usize) -> BatchError {
    match e {
        BatchError::Input { path, detail } => BatchError::Input {
            path,
            detail: format!("line {line}: {detail}"),
        },
        other => other,
    }
}

/// A sample of the reference's OakInk-PartialPC tree: `partial_point_cloud.ply`,
/// `viewpoint.json` (its last entry's `guidence` is the task text), `complete.npy` (the
/// ground truth); the category from the sample id's `_CATE_{cat}_`.
fn oakink_case(partial: &Path) -> Result<CaseSpec, BatchError> {
    let dir = partial.parent().unwrap_or(Path::new("."));
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let vp = dir.join("viewpoint.json");
    let mut task = String::new();
    let mut ident = name.clone();
    if vp.is_file() {
        let text = std::fs::read_to_string(&vp).map_err(|e| BatchError::Input {
            path: vp.clone(),
            detail: e.to_string(),
        })?;
        let json: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| BatchError::Input {
                path: vp.clone(),
                detail: format!("not JSON: {e}"),
            })?;
        let last = json.as_array().and_then(|a| a.last()).unwrap_or(&json);
        if let Some(t) = last.get("guidence").and_then(|v| v.as_str()) {
            t.clone_into(&mut task);
        }
        if let Some(s) = last.get("sample_identifier").and_then(|v| v.as_str()) {
            s.clone_into(&mut ident);
        }
    }
    let category = ident
        .split_once("_CATE_")
        .map(|(_, rest)| rest.split("_OBJ").next().unwrap_or(rest).to_owned());
    let complete = dir.join("complete.npy");
    let own = ["reference_grasps.npz", "reference_grasps.json"]
        .iter()
        .map(|f| dir.join(f))
        .find(|p| p.is_file());
    Ok(CaseSpec {
        reference_key: oakink_reference_key(&ident),
        reference_grasps: own,
        id: sanitize(&name),
        input: partial.to_path_buf(),
        category,
        task,
        sensor: None,
        up: None,
        object: None,
        truth: complete.is_file().then_some(complete),
        origin: "OakInk-PartialPC sample (the reference's tree)".into(),
    })
}

/// A case from `fields` (paths relative to `base`); `source` names the file in errors.
fn spec(fields: Fields, base: &Path, source: &Path, origin: &str) -> Result<CaseSpec, BatchError> {
    let err = |detail: String| BatchError::Input {
        path: source.to_path_buf(),
        detail,
    };
    let rel = |p: PathBuf| if p.is_absolute() { p } else { base.join(p) };
    let input = rel(fields
        .input
        .ok_or_else(|| err("a case needs an input".into()))?);
    let sensor = match fields.sensor {
        Some(v) => Some(point(&v, base).map_err(|d| err(format!("sensor: {d}")))?),
        None => None,
    };
    let up = match fields.up {
        Some(v) => Some(axis(&v).map_err(|d| err(format!("up: {d}")))?),
        None => None,
    };
    let id = fields.id.unwrap_or_else(|| {
        input
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    });
    Ok(CaseSpec {
        id: sanitize(&id),
        input,
        category: fields.category,
        task: fields.task.unwrap_or_default(),
        sensor,
        up,
        object: fields.object.map(rel),
        truth: fields.truth.map(rel),
        origin: fields.origin.unwrap_or_else(|| origin.to_owned()),
        reference_grasps: fields.reference_grasps.map(rel),
        reference_key: None,
    })
}

/// `{cat}-{intent}-{oid}` of an OakInk-PartialPC sample id
/// (`OIShape_partial_{split}_CATE_{cat}_OBJ({oid})_INT({intent})_…`): the key of the
/// reference's `res_diffuser.pkl`.
fn oakink_reference_key(ident: &str) -> Option<String> {
    let between = |open: &str| -> Option<&str> {
        let (_, rest) = ident.split_once(open)?;
        rest.split_once(')').map(|(v, _)| v)
    };
    let (_, rest) = ident.split_once("_CATE_")?;
    let cat = rest.split_once("_OBJ(")?.0;
    Some(format!("{cat}-{}-{}", between("_INT(")?, between("_OBJ(")?))
}

/// Gives each case without reference grasps the file of `dir` that holds its own: for an
/// OakInk-PartialPC sample `{cat}-{intent}-{oid}.npz` (what
/// `scripts/convert_reference_grasps.py` writes), else `ID.npz` or `ID.json`. Returns how
/// many cases got one.
pub fn attach_reference_grasps(cases: &mut [CaseSpec], dir: &Path) -> usize {
    let mut n = 0;
    for c in cases.iter_mut().filter(|c| c.reference_grasps.is_none()) {
        let mut names = Vec::new();
        if let Some(k) = &c.reference_key {
            names.push(format!("{k}.npz"));
        }
        names.push(format!("{}.npz", c.id));
        names.push(format!("{}.json", c.id));
        c.reference_grasps = names.iter().map(|f| dir.join(f)).find(|p| p.is_file());
        n += usize::from(c.reference_grasps.is_some());
    }
    n
}

fn three(s: &str) -> Option<[f32; 3]> {
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .ok()?;
    (v.len() == 3 && v.iter().all(|x| x.is_finite())).then(|| [v[0], v[1], v[2]])
}

/// `[x, y, z]`, `"x,y,z"`, or a JSON file with `camera.pose.position`, `pose.position` or
/// `position`.
fn point(v: &serde_json::Value, base: &Path) -> Result<[f32; 3], String> {
    if let Ok(p) = serde_json::from_value::<[f32; 3]>(v.clone()) {
        return if p.iter().all(|x| x.is_finite()) {
            Ok(p)
        } else {
            Err("not finite".into())
        };
    }
    let s = v.as_str().ok_or("neither [x, y, z] nor text")?;
    if let Some(p) = three(s) {
        return Ok(p);
    }
    let path = base.join(s);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| format!("neither x,y,z nor a readable file {}: {e}", path.display()))?;
    let json: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    crate::geom::camera::sensor_position(&json).map_err(|why| format!("{}: {why}", path.display()))
}

/// `[x, y, z]`, `"x,y,z"` or an axis name, as a unit vector.
fn axis(v: &serde_json::Value) -> Result<[f32; 3], String> {
    let p = if let Ok(p) = serde_json::from_value::<[f32; 3]>(v.clone()) {
        p
    } else {
        let s = v.as_str().ok_or("neither [x, y, z] nor text")?.trim();
        match s {
            "x" | "+x" => [1.0, 0.0, 0.0],
            "-x" => [-1.0, 0.0, 0.0],
            "y" | "+y" => [0.0, 1.0, 0.0],
            "-y" => [0.0, -1.0, 0.0],
            "z" | "+z" => [0.0, 0.0, 1.0],
            "-z" => [0.0, 0.0, -1.0],
            _ => three(s).ok_or_else(|| format!("{s:?} is no axis"))?,
        }
    };
    let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    if n.is_finite() && n > 0.0 {
        Ok(p.map(|x| x / n))
    } else {
        Err("a zero or non-finite vector".into())
    }
}

/// Letters, digits, `-`, `_` and `.`; anything else becomes `_`.
#[must_use]
pub fn sanitize(id: &str) -> String {
    let s: String = id
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    let s = s.trim_start_matches('.').to_owned();
    if s.is_empty() { "case".to_owned() } else { s }
}

/// Repeated ids get `-2`, `-3`, … in order.
fn unique_ids(cases: &mut [CaseSpec]) {
    let mut seen = BTreeSet::new();
    for c in cases.iter_mut() {
        let mut id = c.id.clone();
        let mut k = 2;
        while !seen.insert(id.clone()) {
            id = format!("{}-{k}", c.id);
            k += 1;
        }
        c.id = id;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sidecars_manifests_and_oakink_trees_become_cases() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        std::fs::write(d.join("a.xyz"), "0 0 0\n1 0 0\n0 1 0\n").unwrap();
        std::fs::write(d.join("a_mesh.stl"), "solid x\nendsolid x\n").unwrap();
        std::fs::write(
            d.join("a.json"),
            r#"{"category": "mug", "task": "pour", "sensor": [0, 1, 2], "up": "z",
                "object": "a_mesh.stl"}"#,
        )
        .unwrap();
        std::fs::write(d.join("b.xyz"), "0 0 0\n").unwrap();
        let cases = collect(&[d.to_path_buf()]).unwrap();
        // The mesh a sidecar names is no case of its own.
        assert_eq!(
            cases.iter().map(|c| c.id.as_str()).collect::<Vec<_>>(),
            ["a", "b"]
        );
        assert_eq!(cases[0].category.as_deref(), Some("mug"));
        assert_eq!(cases[0].sensor, Some([0.0, 1.0, 2.0]));
        assert_eq!(cases[0].up, Some([0.0, 0.0, 1.0]));
        assert_eq!(cases[0].object, Some(d.join("a_mesh.stl")));
        assert_eq!(cases[1].category, None);

        let m = d.join("m.csv");
        std::fs::write(
            &m,
            "input,category,task,sensor\na.xyz,bowl,hold it,0 0 1\na.xyz,cup,,\n",
        )
        .unwrap();
        let cases = collect(&[m]).unwrap();
        assert_eq!(cases[0].id, "a");
        assert_eq!(cases[1].id, "a-2");
        assert_eq!(cases[0].sensor, Some([0.0, 0.0, 1.0]));
        assert_eq!(cases[1].task, "");

        let j = d.join("m.jsonl");
        std::fs::write(
            &j,
            "{\"input\": \"b.xyz\", \"category\": \"pen\"}\n{\"oops\": 1}\n",
        )
        .unwrap();
        let e = collect(&[j]).unwrap_err().to_string();
        assert!(e.contains("m.jsonl") && e.contains("line 2"), "{e}");

        let t = d.join("tree/OIShape_partial_test_CATE_mug_OBJ(o1)_INT(use)_SUB(s)_TS(1)");
        std::fs::create_dir_all(&t).unwrap();
        std::fs::write(t.join("partial_point_cloud.ply"), "").unwrap();
        std::fs::write(t.join("complete.npy"), "").unwrap();
        std::fs::write(
            t.join("viewpoint.json"),
            r#"[{}, {"final_viewpoint": [0, 0, 1], "guidence": "drink from the mug"}]"#,
        )
        .unwrap();
        let cases = collect(&[d.join("tree")]).unwrap();
        assert_eq!(cases.len(), 1);
        assert_eq!(cases[0].category.as_deref(), Some("mug"));
        assert_eq!(cases[0].task, "drink from the mug");
        assert!(cases[0].truth.is_some());
        assert!(!cases[0].id.contains('('));
        assert_eq!(cases[0].reference_key.as_deref(), Some("mug-use-o1"));
        assert_eq!(cases[0].reference_grasps, None);

        // The converter's folder: by the reference's key, else by id.
        let refs = d.join("refs");
        std::fs::create_dir_all(&refs).unwrap();
        std::fs::write(refs.join("mug-use-o1.npz"), "").unwrap();
        let mut cases = collect(&[d.join("tree")]).unwrap();
        assert_eq!(attach_reference_grasps(&mut cases, &refs), 1);
        assert_eq!(cases[0].reference_grasps, Some(refs.join("mug-use-o1.npz")));
        let mut cases = collect(&[d.join("m.csv")]).unwrap();
        std::fs::write(refs.join("a-2.json"), "").unwrap();
        assert_eq!(attach_reference_grasps(&mut cases, &refs), 1);
        assert_eq!(cases[1].reference_grasps, Some(refs.join("a-2.json")));
    }
}
