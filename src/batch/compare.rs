//! `tosc compare RUN_A RUN_B`: per-case deltas between two batches over the same cases
//! (other parameters, another model or generator), regressions and improvements ranked.

use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::html::esc;
use super::{BatchError, CaseReport, Status, read_manifest, read_reports};

/// Relative change of the restored CD-ℓ2 below which a case counts as unchanged.
pub const CD_TOLERANCE: f64 = 0.05;

/// One case in both runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseDelta {
    /// The case id.
    pub id: String,
    /// Status in A and in B.
    pub status: (Status, Status),
    /// Restored CD-ℓ2 (m²) in A and B.
    pub cd_l2: (Option<f64>, Option<f64>),
    /// `ln(B / A)` of the restored CD-ℓ2: > 0 worse in B.
    pub log_cd_ratio: Option<f64>,
    /// Chosen candidate in A and B.
    pub chosen: (Option<usize>, Option<usize>),
    /// Mean penetration depth, cm, in A and B.
    pub depth_cm: (Option<f64>, Option<f64>),
    /// Contact ratio, %, in A and B.
    pub contact_percent: (Option<f64>, Option<f64>),
    /// Flags raised in B only.
    pub new_flags: Vec<String>,
    /// Flags raised in A only.
    pub cleared_flags: Vec<String>,
    /// `regression`, `improvement` or `same`.
    pub verdict: String,
    /// Higher is a worse regression (status worse first, then CD, then new flags).
    pub severity: f64,
}

/// The comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// Run A's folder name.
    pub a: String,
    /// Run B's folder name.
    pub b: String,
    /// Cases in both, regressions first (worst first), then improvements (best first),
    /// then the unchanged.
    pub cases: Vec<CaseDelta>,
    /// Cases only in A.
    pub only_a: Vec<String>,
    /// Cases only in B.
    pub only_b: Vec<String>,
    /// Counts.
    pub regressions: usize,
    /// Counts.
    pub improvements: usize,
    /// Counts.
    pub unchanged: usize,
    /// Flag counts per rule in A and B.
    pub flag_counts: Vec<(String, usize, usize)>,
}

fn rank(s: Status) -> i32 {
    match s {
        Status::Ok => 0,
        Status::TimedOut => 1,
        Status::Failed => 2,
    }
}

fn delta(a: &CaseReport, b: &CaseReport) -> CaseDelta {
    let cd = |r: &CaseReport| r.figures.truth.as_ref().and_then(|t| t.restored_cd_l2);
    let (ca, cb) = (cd(a), cd(b));
    let log_cd_ratio = match (ca, cb) {
        (Some(x), Some(y)) if x > 0.0 && y > 0.0 => Some((y / x).ln()),
        _ => None,
    };
    let rules = |r: &CaseReport| r.flags.iter().map(|f| f.rule.clone()).collect::<Vec<_>>();
    let (fa, fb) = (rules(a), rules(b));
    let new_flags: Vec<String> = fb.iter().filter(|f| !fa.contains(f)).cloned().collect();
    let cleared_flags: Vec<String> = fa.iter().filter(|f| !fb.contains(f)).cloned().collect();
    let status_step = rank(b.status) - rank(a.status);
    let tol = (1.0 + CD_TOLERANCE).ln();
    let cd_step = log_cd_ratio.map_or(0.0, |l| if l.abs() > tol { l } else { 0.0 });
    #[allow(clippy::cast_precision_loss)]
    let flag_step = new_flags.len() as f64 - cleared_flags.len() as f64;
    let severity = f64::from(status_step) * 100.0 + cd_step * 10.0 + flag_step;
    let verdict = if status_step > 0
        || (status_step == 0 && (cd_step > 0.0 || (cd_step == 0.0 && flag_step > 0.0)))
    {
        "regression"
    } else if status_step < 0 || cd_step < 0.0 || flag_step < 0.0 {
        "improvement"
    } else {
        "same"
    };
    let g = |r: &CaseReport, f: fn(&super::GraspFigures) -> f64| r.figures.grasps.as_ref().map(f);
    CaseDelta {
        id: a.id.clone(),
        status: (a.status, b.status),
        cd_l2: (ca, cb),
        log_cd_ratio,
        chosen: (a.figures.chosen, b.figures.chosen),
        depth_cm: (g(a, |x| x.depth_cm), g(b, |x| x.depth_cm)),
        contact_percent: (g(a, |x| x.contact_percent), g(b, |x| x.contact_percent)),
        new_flags,
        cleared_flags,
        verdict: verdict.to_owned(),
        severity,
    }
}

/// Compares the run directories `a` and `b`.
///
/// # Errors
/// [`BatchError::Run`] when either is no run directory.
pub fn compare(a: &Path, b: &Path) -> Result<Comparison, BatchError> {
    let (ma, mb) = (read_manifest(a)?, read_manifest(b)?);
    let (ra, rb) = (read_reports(a, &ma)?, read_reports(b, &mb)?);
    let mut cases = Vec::new();
    let mut only_a = Vec::new();
    for x in &ra {
        match rb.iter().find(|y| y.id == x.id) {
            Some(y) => cases.push(delta(x, y)),
            None => only_a.push(x.id.clone()),
        }
    }
    let only_b = rb
        .iter()
        .filter(|y| !ra.iter().any(|x| x.id == y.id))
        .map(|y| y.id.clone())
        .collect();
    let order = |d: &CaseDelta| match d.verdict.as_str() {
        "regression" => 0,
        "improvement" => 1,
        _ => 2,
    };
    cases.sort_by(|x, y| {
        order(x)
            .cmp(&order(y))
            .then_with(|| match order(x) {
                0 => y.severity.total_cmp(&x.severity),
                _ => x.severity.total_cmp(&y.severity),
            })
            .then_with(|| x.id.cmp(&y.id))
    });
    let count = |v: &str| cases.iter().filter(|d| d.verdict == v).count();
    let mut rules: Vec<String> = ra
        .iter()
        .chain(&rb)
        .flat_map(|r| r.flags.iter().map(|f| f.rule.clone()))
        .collect();
    rules.sort();
    rules.dedup();
    let n = |rs: &[CaseReport], rule: &str| {
        rs.iter()
            .filter(|r| r.flags.iter().any(|f| f.rule == rule))
            .count()
    };
    let name = |p: &Path| {
        p.file_name().map_or_else(
            || p.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        )
    };
    Ok(Comparison {
        a: name(a),
        b: name(b),
        regressions: count("regression"),
        improvements: count("improvement"),
        unchanged: count("same"),
        flag_counts: rules
            .iter()
            .map(|r| (r.clone(), n(&ra, r), n(&rb, r)))
            .collect(),
        cases,
        only_a,
        only_b,
    })
}

/// The comparison as one self-contained page.
#[must_use]
pub fn page(c: &Comparison) -> String {
    let f = |v: Option<f64>, k: f64, d: usize| {
        v.map_or_else(|| "–".to_owned(), |x| format!("{:.*}", d, x * k))
    };
    let mut s = String::from(
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>TOSC batch comparison</title>\
         <style>body{font:14px system-ui,sans-serif;margin:1.5em}table{border-collapse:collapse}\
         th,td{border-bottom:1px solid #ddd;padding:3px 6px;text-align:left}\
         tr.regression td{background:#fdecea}tr.improvement td{background:#e8f5e9}</style></head><body>",
    );
    let _ = write!(
        s,
        "<h1>{} → {}</h1><p>{} regressions, {} improvements, {} unchanged (restored CD-ℓ2 within \
         {:.0} %); {} cases only in A, {} only in B.</p><h2>Flags</h2><table><tr><th>rule</th>\
         <th>A</th><th>B</th></tr>",
        esc(&c.a),
        esc(&c.b),
        c.regressions,
        c.improvements,
        c.unchanged,
        CD_TOLERANCE * 100.0,
        c.only_a.len(),
        c.only_b.len()
    );
    for (rule, a, b) in &c.flag_counts {
        let _ = write!(s, "<tr><td>{}</td><td>{a}</td><td>{b}</td></tr>", esc(rule));
    }
    s += "</table><h2>Cases</h2><table id=\"cases\"><tr><th>case</th><th>verdict</th><th>status</th>\
          <th>CD ×10⁴ A</th><th>CD ×10⁴ B</th><th>B ÷ A</th><th>chosen</th><th>pen. cm</th>\
          <th>contact %</th><th>new flags</th><th>cleared</th></tr>";
    for d in &c.cases {
        let st = |x: Status| {
            serde_json::to_value(x)
                .ok()
                .and_then(|v| v.as_str().map(str::to_owned))
                .unwrap_or_default()
        };
        let _ = write!(
            s,
            "<tr class=\"{v}\" data-id=\"{id}\"><td>{id}</td><td>{v}</td><td>{} → {}</td><td>{}</td><td>{}</td>\
             <td>{}</td><td>{} → {}</td><td>{} → {}</td><td>{} → {}</td><td>{}</td><td>{}</td></tr>",
            st(d.status.0),
            st(d.status.1),
            f(d.cd_l2.0, 1e4, 3),
            f(d.cd_l2.1, 1e4, 3),
            f(d.log_cd_ratio.map(f64::exp), 1.0, 2),
            d.chosen.0.map_or("–".into(), |x| x.to_string()),
            d.chosen.1.map_or("–".into(), |x| x.to_string()),
            f(d.depth_cm.0, 1.0, 2),
            f(d.depth_cm.1, 1.0, 2),
            f(d.contact_percent.0, 1.0, 0),
            f(d.contact_percent.1, 1.0, 0),
            esc(&d.new_flags.join(", ")),
            esc(&d.cleared_flags.join(", ")),
            v = d.verdict,
            id = esc(&d.id),
        );
    }
    s += "</table></body></html>\n";
    s
}
