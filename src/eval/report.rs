//! The evaluation's tables: per frame, a row per method (the floor, the input, each
//! variant) of means with 95 % bootstrap intervals; each ablation against the full method
//! on the same samples; per-category means; the markdown form of all of it.

use std::fmt::Write as _;

use serde::Serialize;

use super::stats::{Interval, Verdict, bootstrap_mean, paired};
use super::{EvalReport, Figures, SampleResult, Scores, Variant};

/// Seed of every bootstrap (the tables repeat exactly).
const SEED: u64 = 0x7005_c0ff_ee00;

/// The frame figures are in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Frame {
    /// Metres in the object frame; F-Score at 1 cm; DCD on squared metres.
    Metres,
    /// Both clouds moved and scaled by the ground truth's centroid and radius; F-Score at
    /// 1 % of the radius.
    UnitSphere,
}

impl Frame {
    /// Both, in table order.
    pub const ALL: [Self; 2] = [Self::Metres, Self::UnitSphere];

    /// What the frame's figures mean, for every output.
    #[must_use]
    pub fn description(self) -> &'static str {
        match self {
            Self::Metres => {
                "metres, object frame: CD-l2 in m^2 (mean squared nearest distance both ways, \
                 no 1/2), F-Score at 0.01 m, DCD alpha 1000 on m^2"
            }
            Self::UnitSphere => {
                "unit sphere of the ground truth (centroid, radius 1): CD-l2 in radius^2, \
                 F-Score at 0.01 radius, DCD alpha 1000"
            }
        }
    }

    /// The F-Score column's heading.
    fn f_heading(self) -> &'static str {
        match self {
            Self::Metres => "F@1cm",
            Self::UnitSphere => "F@1%",
        }
    }
}

/// The three figures of one row, each a mean with its interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Cells {
    /// CD-ℓ2 (the frame's units squared).
    pub cd_l2: Interval,
    /// F-Score.
    pub fscore: Interval,
    /// DCD.
    pub dcd: Interval,
}

impl Cells {
    fn of(figures: &[Figures], seed: u64) -> Self {
        let col = |f: fn(&Figures) -> f64, k: u64| {
            bootstrap_mean(&figures.iter().map(f).collect::<Vec<_>>(), seed ^ k)
        };
        Self {
            cd_l2: col(|f| f.cd_l2, 1),
            fscore: col(|f| f.fscore, 2),
            dcd: col(|f| f.dcd, 3),
        }
    }
}

/// One method's row.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// `floor`, `input` or the variant's label.
    pub name: String,
    /// Against the whole ground truth.
    pub overall: Cells,
    /// On the task region, over the samples where it is defined.
    pub task: Cells,
}

/// One frame's table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Table {
    /// The frame.
    pub frame: Frame,
    /// What its figures mean ([`Frame::description`]).
    pub units: String,
    /// The floor, the input, then the variants.
    pub rows: Vec<Row>,
}

/// The rows of every sample for `name`: the floor, the input or a variant.
fn scores_of<'a>(
    samples: impl IntoIterator<Item = &'a SampleResult>,
    name: &str,
) -> Vec<&'a Scores> {
    samples
        .into_iter()
        .filter_map(|s| match name {
            "floor" => Some(&s.floor),
            "input" => Some(&s.input),
            _ => s
                .variants
                .iter()
                .find(|(v, _)| v.label() == name)
                .map(|(_, r)| r),
        })
        .collect()
}

/// Row names in table order.
fn names(variants: &[Variant]) -> Vec<String> {
    ["floor", "input"]
        .into_iter()
        .map(str::to_owned)
        .chain(variants.iter().map(|v| v.label().to_owned()))
        .collect()
}

/// Both frames' tables.
#[must_use]
pub fn tables(samples: &[SampleResult], variants: &[Variant]) -> Vec<Table> {
    Frame::ALL
        .into_iter()
        .map(|frame| Table {
            frame,
            units: frame.description().to_owned(),
            rows: names(variants)
                .into_iter()
                .enumerate()
                .map(|(k, name)| {
                    let scores = scores_of(samples, &name);
                    let overall: Vec<Figures> =
                        scores.iter().map(|s| s.of(frame).overall).collect();
                    let task: Vec<Figures> =
                        scores.iter().filter_map(|s| s.of(frame).task).collect();
                    let seed = SEED ^ ((k as u64) << 8);
                    Row {
                        overall: Cells::of(&overall, seed),
                        task: Cells::of(&task, seed ^ 0x10),
                        name,
                    }
                })
                .collect(),
        })
        .collect()
}

/// An ablation against the full method on the same samples, in metres.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Separation {
    /// The ablation.
    pub variant: Variant,
    /// How much better the full method's CD-ℓ2 is (ablation − full, m²; positive: the full
    /// method is closer), with its interval.
    pub cd_l2_gain: Interval,
    /// Its verdict.
    pub cd_l2: Verdict,
    /// F@1cm gain (full − ablation).
    pub fscore_gain: Interval,
    /// Its verdict.
    pub fscore: Verdict,
    /// DCD gain (ablation − full).
    pub dcd_gain: Interval,
    /// Its verdict.
    pub dcd: Verdict,
}

/// Each ablation against the full method (paired differences over the samples).
#[must_use]
pub fn separation(samples: &[SampleResult], variants: &[Variant]) -> Vec<Separation> {
    let full = scores_of(samples, Variant::Full.label());
    variants
        .iter()
        .filter(|&&v| v != Variant::Full)
        .enumerate()
        .map(|(k, &v)| {
            let other = scores_of(samples, v.label());
            let gain = |f: fn(&Figures) -> f64, sign: f64| -> Vec<f64> {
                other
                    .iter()
                    .zip(&full)
                    .map(|(o, fu)| sign * (f(&o.metres.overall) - f(&fu.metres.overall)))
                    .collect()
            };
            let seed = SEED ^ ((k as u64 + 1) << 16);
            let (cd_l2_gain, cd_l2) = paired(&gain(|f| f.cd_l2, 1.0), seed);
            let (fscore_gain, fscore) = paired(&gain(|f| f.fscore, -1.0), seed ^ 1);
            let (dcd_gain, dcd) = paired(&gain(|f| f.dcd, 1.0), seed ^ 2);
            Separation {
                variant: v,
                cd_l2_gain,
                cd_l2,
                fscore_gain,
                fscore,
                dcd_gain,
                dcd,
            }
        })
        .collect()
}

/// The full method's grasps over the samples (each sample's mean over its K grasps).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GraspRow {
    /// Grasps per sample.
    pub per_sample: usize,
    /// Penetration depth, cm.
    pub depth_cm: Interval,
    /// Penetration volume, cm³.
    pub volume_cm3: Interval,
    /// Grasps in contact, %.
    pub contact_percent: Interval,
}

/// The grasp row, when the samples have grasps.
#[must_use]
pub fn grasps(samples: &[SampleResult]) -> Option<GraspRow> {
    let g: Vec<&super::GraspFigures> = samples.iter().filter_map(|s| s.grasps.as_ref()).collect();
    let first = g.first()?;
    let col = |f: fn(&super::GraspFigures) -> f64, k: u64| {
        bootstrap_mean(
            &g.iter().map(|x| f(x)).collect::<Vec<_>>(),
            SEED ^ (0x6a00 + k),
        )
    };
    Some(GraspRow {
        per_sample: first.count,
        depth_cm: col(|x| x.depth_cm, 1),
        volume_cm3: col(|x| x.volume_cm3, 2),
        contact_percent: col(|x| x.contact_percent, 3),
    })
}

/// One category's means (metres).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CategoryRow {
    /// The category.
    pub category: String,
    /// Its samples.
    pub samples: usize,
    /// The priors that served its samples (family names or `generic`, distinct, in order).
    pub priors: Vec<String>,
    /// Per row name (floor, input, variants): mean CD-ℓ2 (m²) and F@1cm.
    pub rows: Vec<(String, f64, f64)>,
}

impl CategoryRow {
    /// Mean CD-ℓ2 of a row by name.
    #[must_use]
    pub fn cd(&self, name: &str) -> Option<f64> {
        self.rows.iter().find(|r| r.0 == name).map(|r| r.1)
    }
}

/// The headline of a benchmark: per group (category or YCB object), how the full method's
/// mean CD-ℓ2 compares with the input's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Headline {
    /// Groups.
    pub groups: usize,
    /// Groups whose full-method CD-ℓ2 is at most half the input's.
    pub twice_closer: usize,
    /// Groups whose full-method CD-ℓ2 is above the input's.
    pub worse: usize,
    /// Median over groups of full-method CD-ℓ2 over the floor's.
    pub median_over_floor: f64,
    /// Samples whose family prior was fitted upside down (its up axis below the horizon of
    /// the object frame's +y), and samples with a family prior.
    pub upside_down: (usize, usize),
}

/// The headline of `samples` grouped as `categories` (see [`Headline`]).
#[must_use]
pub fn headline(samples: &[SampleResult], categories: &[CategoryRow]) -> Headline {
    let full = Variant::Full.label();
    let (mut twice, mut worse) = (0, 0);
    let mut ratios = Vec::new();
    for c in categories {
        if let (Some(i), Some(f), Some(fl)) = (c.cd("input"), c.cd(full), c.cd("floor")) {
            if f <= 0.5 * i {
                twice += 1;
            }
            if f > i {
                worse += 1;
            }
            ratios.push(f / fl.max(1e-12));
        }
    }
    ratios.sort_by(f64::total_cmp);
    let median_over_floor = ratios.get(ratios.len() / 2).copied().unwrap_or(f64::NAN);
    let family: Vec<&SampleResult> = samples.iter().filter(|s| s.prior_up.is_some()).collect();
    let down = family
        .iter()
        .filter(|s| s.prior_up.is_some_and(|u| u[1] < 0.0))
        .count();
    Headline {
        groups: categories.len(),
        twice_closer: twice,
        worse,
        median_over_floor,
        upside_down: (down, family.len()),
    }
}

/// How the DAE's choice ranks among a sample's fused candidates by their distance to the
/// truth (CD-ℓ2, metres), over the samples with at least two candidates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Ranking {
    /// The share of the other candidates that are farther from the truth than the chosen
    /// one (ties count half), per sample: the chance that the choice beats a candidate
    /// drawn at random from the rest. Chance level 0.5.
    pub beats_random: Interval,
    /// Samples whose chosen candidate is the closest of all.
    pub closest: usize,
    /// The expected count of that by chance (the sum of 1 / candidates).
    pub closest_by_chance: f64,
    /// Samples ranked.
    pub samples: usize,
}

/// The DAE's ranking over `samples` (see [`Ranking`]); `None` when no sample has two
/// candidates.
#[must_use]
pub fn ranking(samples: &[SampleResult]) -> Option<Ranking> {
    let (mut beats, mut closest, mut chance) = (Vec::new(), 0, 0.0);
    for s in samples.iter().filter(|s| s.candidates.len() >= 2) {
        let Some(&mine) = s.candidates.get(s.chosen) else {
            continue;
        };
        let others = s.candidates.len() - 1;
        let score: f64 = s
            .candidates
            .iter()
            .enumerate()
            .filter(|&(i, _)| i != s.chosen)
            .map(|(_, &c)| match c.total_cmp(&mine) {
                std::cmp::Ordering::Greater => 1.0,
                std::cmp::Ordering::Equal => 0.5,
                std::cmp::Ordering::Less => 0.0,
            })
            .sum();
        beats.push(score / others as f64);
        if s.candidates.iter().all(|&c| c >= mine) {
            closest += 1;
        }
        chance += 1.0 / s.candidates.len() as f64;
    }
    (!beats.is_empty()).then(|| Ranking {
        beats_random: bootstrap_mean(&beats, 7),
        closest,
        closest_by_chance: chance,
        samples: beats.len(),
    })
}

/// Per-category means, in metres.
#[must_use]
pub fn categories(samples: &[SampleResult], variants: &[Variant]) -> Vec<CategoryRow> {
    let mut cats: Vec<String> = Vec::new();
    for s in samples {
        let c = s.group.clone();
        if !cats.contains(&c) {
            cats.push(c);
        }
    }
    cats.into_iter()
        .map(|c| {
            let mine: Vec<&SampleResult> = samples.iter().filter(|s| s.group == c).collect();
            let rows = names(variants)
                .into_iter()
                .map(|name| {
                    let sc = scores_of(mine.iter().copied(), &name);
                    let n = sc.len().max(1) as f64;
                    let cd = sc.iter().map(|s| s.metres.overall.cd_l2).sum::<f64>() / n;
                    let f = sc.iter().map(|s| s.metres.overall.fscore).sum::<f64>() / n;
                    (name, cd, f)
                })
                .collect();
            let mut priors: Vec<String> = Vec::new();
            for s in &mine {
                let name = prior_family(s.prior.as_deref());
                if !priors.contains(&name) {
                    priors.push(name);
                }
            }
            CategoryRow {
                category: c,
                samples: mine.len(),
                priors,
                rows,
            }
        })
        .collect()
}

/// "mug" of "prior:mug template 3", "generic" of "prior:generic (…)", "none".
fn prior_family(describe: Option<&str>) -> String {
    describe
        .and_then(|d| d.strip_prefix("prior:"))
        .and_then(|d| d.split([' ', '(']).next())
        .unwrap_or("none")
        .to_owned()
}

/// `mean [lo, hi]` with `digits` decimals.
fn cell(i: Interval, digits: usize) -> String {
    if i.n == 0 {
        return "–".to_owned();
    }
    format!("{:.d$} [{:.d$}, {:.d$}]", i.mean, i.lo, i.hi, d = digits)
}

fn verdict(v: Verdict) -> &'static str {
    match v {
        Verdict::FullBetter => "full better",
        Verdict::FullWorse => "full worse",
        Verdict::NotSeparated => "not separated",
    }
}

/// One frame's table as markdown.
fn table_markdown(out: &mut String, t: &Table) {
    let f = t.frame.f_heading();
    let _ = writeln!(
        out,
        "| method | CD-ℓ2 ×10⁴ ↓ | {f} ↑ | DCD ↓ | task CD-ℓ2 ×10⁴ ↓ | task {f} ↑ | task DCD ↓ |"
    );
    let _ = writeln!(out, "| --- | --- | --- | --- | --- | --- | --- |");
    for r in &t.rows {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {} |",
            r.name,
            cell(r.overall.cd_l2.scaled(1e4), 3),
            cell(r.overall.fscore, 3),
            cell(r.overall.dcd, 3),
            cell(r.task.cd_l2.scaled(1e4), 3),
            cell(r.task.fscore, 3),
            cell(r.task.dcd, 3),
        );
    }
}

/// The report as markdown: the metre table, the unit-sphere table, the paired comparisons
/// and the per-category table, with what ran under them.
#[must_use]
#[allow(clippy::too_many_lines)] // the report's sections, in the order they print
pub fn markdown(report: &EvalReport) -> String {
    let mut out = String::new();
    for t in &report.tables {
        let title = match t.frame {
            Frame::Metres => "Metres, object frame",
            Frame::UnitSphere => "Unit sphere of the ground truth",
        };
        let _ = writeln!(out, "**{title}** ({})\n", t.units);
        table_markdown(&mut out, t);
        out.push('\n');
    }
    if !report.separation.is_empty() {
        let _ = writeln!(
            out,
            "**Full method against each ablation** (metres, paired over the same samples: \
             the ablation's figure minus the full method's, so positive is the full method \
             better; F-Score the other way round)\n"
        );
        let _ = writeln!(out, "| ablation | ΔCD-ℓ2 ×10⁴ | ΔF@1cm | ΔDCD |");
        let _ = writeln!(out, "| --- | --- | --- | --- |");
        for s in &report.separation {
            let _ = writeln!(
                out,
                "| {} | {}: {} | {}: {} | {}: {} |",
                s.variant.label(),
                cell(s.cd_l2_gain.scaled(1e4), 3),
                verdict(s.cd_l2),
                cell(s.fscore_gain, 3),
                verdict(s.fscore),
                cell(s.dcd_gain, 3),
                verdict(s.dcd),
            );
        }
        out.push('\n');
    }
    if let Some(g) = &report.grasps {
        grasps_markdown(&mut out, g);
    }
    if let Some(first) = report.categories.first() {
        let heads: Vec<&str> = first.rows.iter().map(|(n, _, _)| n.as_str()).collect();
        let _ = writeln!(
            out,
            "**Per category** (metres: CD-ℓ2 ×10⁴ / F@1cm, means; prior: which served \
             its samples)\n\n| category | prior | n | {} |",
            heads.join(" | ")
        );
        let _ = writeln!(out, "| --- | --- | --- |{}", " --- |".repeat(heads.len()));
        for c in &report.categories {
            let cells: Vec<String> = c
                .rows
                .iter()
                .map(|(_, cd, f)| format!("{:.3} / {f:.3}", cd * 1e4))
                .collect();
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} |",
                c.category,
                c.priors.join(", "),
                c.samples,
                cells.join(" | ")
            );
        }
        out.push('\n');
        let h = &report.headline;
        let _ = writeln!(
            out,
            "**Headline**: the full method is at least 2× closer (mean CD-ℓ2, metres) than \
             the input on {} of {} categories and farther than the input on {}; median \
             over categories of its CD-ℓ2 over the floor's: {:.1}×. Family priors fitted \
             upside down (up axis below the horizon): {} of {} samples.\n",
            h.twice_closer,
            h.groups,
            h.worse,
            h.median_over_floor,
            h.upside_down.0,
            h.upside_down.1
        );
    }
    if let Some(r) = &report.ranking {
        let b = r.beats_random;
        let _ = writeln!(
            out,
            "**The DAE's choice** among the fused candidates, by their CD-ℓ2 to the truth \
             (metres): it beats a candidate drawn at random from the others {:.2} [{:.2}, \
             {:.2}] of the time (chance 0.50) and is the closest of all on {} of {} samples \
             (chance {:.1}).\n",
            b.mean, b.lo, b.hi, r.closest, r.samples, r.closest_by_chance
        );
    }
    let what = match report.params.benchmark {
        super::Benchmark::Procedural => format!(
            "procedural samples, virtual scans (stream seed {}; the 11 categories and 4 \
             intents in turn)",
            report.params.seed
        ),
        super::Benchmark::Ycb(split) => format!(
            "virtual scans of the YCB {} meshes ({} per object: elevations 20°-65°, noise, \
             occlusion, 5 % dropout; tasks hold and use in turn, regions by the height \
             rule; seed {})",
            match split {
                super::ycb::Split::Test => "test",
                super::ycb::Split::Train => "train",
            },
            report.params.scans,
            report.params.seed
        ),
    };
    let _ = writeln!(
        out,
        "{} {what}, λ = {:?}, model {}; {}the prior fitted {}. Ground truth: 16 384 \
         points of the true outer surface; predictions 2048 points; floor: a second, \
         independent 2048-point sample of the true surface. Cells: mean [95 % bootstrap \
         interval, {} resamples of the samples].",
        report.samples.len(),
        report.params.scales,
        report.model,
        match (report.params.generic, report.params.prior.is_some()) {
            (true, true) => {
                "every prompt served by the category-agnostic prior (--generic), prior \
                 parameters from --prior (in the JSON); "
            }
            (true, false) => "every prompt served by the category-agnostic prior (--generic); ",
            (false, true) => "prior parameters from --prior (in the JSON); ",
            (false, false) => "",
        },
        if report.params.sensor {
            "from each scan's camera (--sensor)"
        } else {
            "from the estimated view"
        },
        super::stats::RESAMPLES,
    );
    out
}

/// The grasp row as markdown.
fn grasps_markdown(out: &mut String, g: &GraspRow) {
    let _ = writeln!(
        out,
        "**Grasps on the full method's restored shape** ({} FlowGrasp grasps per sample, \
         the shipped model, measured against the true mesh; means over {} samples)\n\n\
         | penetration depth (cm) ↓ | penetration volume (cm³) ↓ | contact (%) ↑ |\n\
         | --- | --- | --- |\n| {} | {} | {} |\n\n\
         For scale only (another benchmark, OakInk-PartialPC, the paper's table of grasps): \
         the paper's method 0.090 cm, 6.87 cm³, 98.30 %; GraspTTA 0.159 cm, 16.39 cm³, \
         96.25 %.\n",
        g.per_sample,
        g.depth_cm.n,
        cell(g.depth_cm, 3),
        cell(g.volume_cm3, 3),
        cell(g.contact_percent, 1),
    );
}
