//! Failure flags: a rules file (TOML; the defaults are `assets/batch/rules.toml`, shipped in
//! the binary) turns each case's figures into flags, each with its value and threshold.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{BatchError, CaseReport, Status};

/// The shipped rules, documented in place.
pub const DEFAULT_RULES: &str = include_str!("../../assets/batch/rules.toml");

/// A rule that is on or off.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Switch {
    /// Whether the rule flags.
    pub enabled: bool,
}

impl Default for Switch {
    fn default() -> Self {
        Self { enabled: true }
    }
}

/// A rule with a bound.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bound {
    /// Whether the rule flags.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// The threshold, in the unit the rule's name gives.
    pub threshold: f64,
}

/// The rule that compares our grasps with the reference's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Margins {
    /// Whether the rule flags.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// How much deeper (cm, mean penetration depth) ours may go than the reference's.
    pub depth_margin_cm: f64,
    /// How many points of contact ratio (%) ours may fall below the reference's.
    pub contact_margin_percent: f64,
}

fn yes() -> bool {
    true
}

const fn bound(threshold: f64) -> Bound {
    Bound {
        enabled: true,
        threshold,
    }
}

/// Every rule. Missing tables keep the shipped values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Rules {
    /// A stage failed.
    pub stage_failed: Switch,
    /// The case ran past its time limit.
    pub timed_out: Switch,
    /// The fitted prior's up is more than `threshold` degrees from gravity's up (the case's
    /// `up`, when known).
    pub prior_upside_down: Bound,
    /// The candidates' plausibilities span less than `threshold` (max − min): the DAE gives
    /// no ranking.
    pub plausibility_saturated: Bound,
    /// Every candidate's plausibility is below `threshold`.
    pub all_implausible: Bound,
    /// The chosen candidate's CD-ℓ2 to the truth over the closest candidate's exceeds
    /// `threshold` (ground truth needed).
    pub chosen_not_closest: Bound,
    /// The restored shape's CD-ℓ2 to the truth over the partial input's exceeds `threshold`
    /// (ground truth needed).
    pub worse_than_input: Bound,
    /// The chosen candidate's alignment stopped at its iteration limit.
    pub icp_not_converged: Switch,
    /// The chosen candidate's task-region RMSE after alignment exceeds `threshold` mm.
    pub task_rmse_mm: Bound,
    /// The grasps' mean penetration depth exceeds `threshold` cm.
    pub penetration_depth_cm: Bound,
    /// The grasps' contact ratio is below `threshold` %.
    pub contact_ratio_percent: Bound,
    /// The grasps' mean simulated displacement exceeds `threshold` cm (when simulated).
    pub displacement_cm: Bound,
    /// Our grasps are worse than the case's reference grasps on the same object.
    pub worse_than_reference: Margins,
}

impl Default for Rules {
    fn default() -> Self {
        Self {
            stage_failed: Switch::default(),
            timed_out: Switch::default(),
            prior_upside_down: bound(90.0),
            plausibility_saturated: bound(1e-3),
            all_implausible: bound(0.5),
            chosen_not_closest: bound(1.1),
            worse_than_input: bound(1.0),
            icp_not_converged: Switch::default(),
            task_rmse_mm: bound(5.0),
            penetration_depth_cm: bound(1.0),
            contact_ratio_percent: bound(90.0),
            displacement_cm: bound(2.0),
            worse_than_reference: Margins {
                enabled: true,
                depth_margin_cm: 0.1,
                contact_margin_percent: 5.0,
            },
        }
    }
}

impl Rules {
    /// Parses a rules file's text; `path` names it in errors.
    ///
    /// # Errors
    /// [`BatchError::Rules`] with the parser's message (line and column).
    pub fn parse(text: &str, path: &Path) -> Result<Self, BatchError> {
        toml::from_str(text).map_err(|e| BatchError::Rules {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })
    }

    /// Reads a rules file.
    ///
    /// # Errors
    /// [`BatchError::Rules`] when it cannot be read or parsed.
    pub fn load(path: &Path) -> Result<Self, BatchError> {
        let text = std::fs::read_to_string(path).map_err(|e| BatchError::Rules {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?;
        Self::parse(&text, path)
    }
}

/// A raised flag.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Flag {
    /// The rule's name (its table in the rules file).
    pub rule: String,
    /// The stage it points at (where the app opens the case).
    pub stage: String,
    /// The measured value (1 for a switch).
    pub value: f64,
    /// The rule's threshold (1 for a switch).
    pub threshold: f64,
    /// One sentence.
    pub message: String,
}

/// The flags `rules` raise on `case`.
#[must_use]
#[allow(clippy::too_many_lines)] // one block per rule, in the rules file's order
pub fn evaluate(case: &CaseReport, rules: &Rules) -> Vec<Flag> {
    let mut out = Vec::new();
    let mut raise = |rule: &str, stage: &str, value: f64, threshold: f64, message: String| {
        out.push(Flag {
            rule: rule.to_owned(),
            stage: stage.to_owned(),
            value,
            threshold,
            message,
        });
    };
    let failed_stage = case
        .error
        .as_ref()
        .and_then(|e| e.stage.clone())
        .unwrap_or_else(|| "input".to_owned());
    match case.status {
        Status::Failed if rules.stage_failed.enabled => raise(
            "stage_failed",
            &failed_stage,
            1.0,
            1.0,
            case.error
                .as_ref()
                .map_or_else(|| "failed".to_owned(), |e| e.message.clone()),
        ),
        Status::TimedOut if rules.timed_out.enabled => raise(
            "timed_out",
            &failed_stage,
            case.seconds,
            case.time_limit_s.unwrap_or(0.0),
            format!(
                "stopped at stage {failed_stage} after {:.1} s",
                case.seconds
            ),
        ),
        _ => {}
    }
    let f = &case.figures;
    let r = &rules.prior_upside_down;
    if r.enabled
        && let Some(a) = f.prior_up_angle_deg
        && a > r.threshold
    {
        raise(
            "prior_upside_down",
            "generate",
            a,
            r.threshold,
            format!("the fitted prior's up is {a:.0}° from gravity's up"),
        );
    }
    if f.plausibility.len() > 1 {
        let (lo, hi) = f
            .plausibility
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &p| {
                (a.min(f64::from(p)), b.max(f64::from(p)))
            });
        let r = &rules.plausibility_saturated;
        if r.enabled && hi - lo < r.threshold {
            raise(
                "plausibility_saturated",
                "score",
                hi - lo,
                r.threshold,
                format!(
                    "every candidate scores {lo:.4}–{hi:.4}: the DAE's plausibility does not \
                     rank them (the choice falls to the logit)"
                ),
            );
        }
    }
    let r = &rules.all_implausible;
    if r.enabled
        && !f.plausibility.is_empty()
        && f.plausibility.iter().all(|&p| f64::from(p) < r.threshold)
    {
        let hi = f
            .plausibility
            .iter()
            .fold(f64::NEG_INFINITY, |a, &p| a.max(f64::from(p)));
        raise(
            "all_implausible",
            "score",
            hi,
            r.threshold,
            format!("no candidate is plausible (best {hi:.3})"),
        );
    }
    if let Some(t) = &f.truth {
        let r = &rules.chosen_not_closest;
        if r.enabled
            && let (Some(chosen), Some(closest)) = (f.chosen, t.closest)
            && let (Some(c), Some(b)) = (
                t.candidates_cd_l2.get(chosen),
                t.candidates_cd_l2.get(closest),
            )
            && *b > 0.0
            && c / b > r.threshold
        {
            raise(
                "chosen_not_closest",
                "restore",
                c / b,
                r.threshold,
                format!(
                    "chose candidate {chosen}, {:.2}× as far from the truth as candidate {closest}",
                    c / b
                ),
            );
        }
        let r = &rules.worse_than_input;
        if r.enabled
            && let Some(restored) = t.restored_cd_l2
            && t.input_cd_l2 > 0.0
            && restored / t.input_cd_l2 > r.threshold
        {
            let ratio = restored / t.input_cd_l2;
            raise(
                "worse_than_input",
                "restore",
                ratio,
                r.threshold,
                format!("the restored shape is {ratio:.2}× as far from the truth as the scan"),
            );
        }
    }
    if let Some(chosen) = f.chosen
        && let Some(icp) = f.icp.get(chosen)
    {
        if rules.icp_not_converged.enabled && !icp.converged {
            raise(
                "icp_not_converged",
                "align",
                f64::from(u32::try_from(icp.iterations).unwrap_or(u32::MAX)),
                1.0,
                format!(
                    "the chosen candidate's alignment stopped at its limit ({} iterations)",
                    icp.iterations
                ),
            );
        }
        let r = &rules.task_rmse_mm;
        if r.enabled
            && let Some(t) = icp.task_rmse_mm
            && t > r.threshold
        {
            raise(
                "task_rmse_mm",
                "align",
                t,
                r.threshold,
                format!("the chosen candidate's task region is {t:.1} mm RMS from the scan's"),
            );
        }
    }
    if let Some(g) = &f.grasps {
        let r = &rules.penetration_depth_cm;
        if r.enabled && g.depth_cm > r.threshold {
            raise(
                "penetration_depth_cm",
                "grasp",
                g.depth_cm,
                r.threshold,
                format!(
                    "the grasps go {:.2} cm into the object on average",
                    g.depth_cm
                ),
            );
        }
        let r = &rules.contact_ratio_percent;
        if r.enabled && g.contact_percent < r.threshold {
            raise(
                "contact_ratio_percent",
                "grasp",
                g.contact_percent,
                r.threshold,
                format!(
                    "only {:.0} % of the grasps touch the object",
                    g.contact_percent
                ),
            );
        }
        let r = &rules.displacement_cm;
        if r.enabled
            && let Some(d) = g.displacement_cm
            && d > r.threshold
        {
            raise(
                "displacement_cm",
                "grasp",
                d,
                r.threshold,
                format!("the object slips {d:.1} cm in the grasps on average"),
            );
        }
    }
    let r = &rules.worse_than_reference;
    if r.enabled
        && let Some(cmp) = &f.reference
    {
        let deeper = cmp.ours.depth_cm - cmp.reference.depth_cm;
        let fewer = cmp.reference.contact_percent - cmp.ours.contact_percent;
        let mut why = Vec::new();
        if deeper > r.depth_margin_cm {
            why.push(format!(
                "{:.2} cm deep against the reference's {:.2} cm",
                cmp.ours.depth_cm, cmp.reference.depth_cm
            ));
        }
        if fewer > r.contact_margin_percent {
            why.push(format!(
                "{:.0} % in contact against the reference's {:.0} %",
                cmp.ours.contact_percent, cmp.reference.contact_percent
            ));
        }
        if !why.is_empty() {
            // The value and threshold of the first criterion that failed.
            let (value, threshold) = if deeper > r.depth_margin_cm {
                (deeper, r.depth_margin_cm)
            } else {
                (fewer, r.contact_margin_percent)
            };
            raise(
                "worse_than_reference",
                "grasp",
                value,
                threshold,
                format!(
                    "our grasps are worse than the reference's on the {}: {}",
                    cmp.against,
                    why.join(", ")
                ),
            );
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_rules_are_the_defaults_and_typos_are_refused() {
        let shipped = Rules::parse(DEFAULT_RULES, Path::new("rules.toml")).unwrap();
        assert_eq!(shipped, Rules::default());
        let partial = Rules::parse(
            "[worse_than_input]\nthreshold = 2.0\n[timed_out]\nenabled = false\n",
            Path::new("r.toml"),
        )
        .unwrap();
        assert!((partial.worse_than_input.threshold - 2.0).abs() < 1e-12);
        assert!(!partial.timed_out.enabled);
        assert_eq!(partial.task_rmse_mm, Rules::default().task_rmse_mm);
        let e = Rules::parse("[worse_than_inptu]\nthreshold = 2\n", Path::new("r.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("r.toml") && e.contains("worse_than_inptu"),
            "{e}"
        );
    }

    fn with_reference(ours: (f64, f64), theirs: (f64, f64)) -> CaseReport {
        let set = |(depth_cm, contact_percent): (f64, f64)| super::super::GraspSetFigures {
            count: 4,
            depth_cm,
            volume_cm3: 0.0,
            contact_percent,
        };
        CaseReport {
            id: "c".into(),
            key: String::new(),
            spec: super::super::CaseSpec {
                id: "c".into(),
                input: "c.ply".into(),
                category: None,
                task: String::new(),
                sensor: None,
                up: None,
                object: None,
                truth: None,
                origin: String::new(),
                reference_grasps: None,
                reference_key: None,
            },
            status: Status::Ok,
            error: None,
            seconds: 0.0,
            time_limit_s: None,
            stages: Vec::new(),
            figures: super::super::Figures {
                reference: Some(super::super::ReferenceFigures {
                    against: "mesh".into(),
                    hand: "shadow".into(),
                    ours: set(ours),
                    reference: set(theirs),
                }),
                ..Default::default()
            },
            flags: Vec::new(),
            files: Vec::new(),
        }
    }

    #[test]
    fn worse_than_reference_flags_past_either_margin() {
        let rules = Rules::default();
        let rule = |c: &CaseReport| {
            evaluate(c, &rules)
                .into_iter()
                .find(|f| f.rule == "worse_than_reference")
        };
        // Within both margins (0.1 cm, 5 points): no flag.
        assert_eq!(rule(&with_reference((0.55, 96.0), (0.5, 100.0))), None);
        let f = rule(&with_reference((0.8, 100.0), (0.5, 100.0))).unwrap();
        assert!((f.value - 0.3).abs() < 1e-9 && (f.threshold - 0.1).abs() < 1e-12);
        assert_eq!(f.stage, "grasp");
        let f = rule(&with_reference((0.5, 80.0), (0.5, 95.0))).unwrap();
        assert!((f.value - 15.0).abs() < 1e-9, "{f:?}");
        assert!(f.message.contains("80 %"), "{}", f.message);
        // Better than the reference: no flag; off: no flag.
        assert_eq!(rule(&with_reference((0.1, 100.0), (0.5, 90.0))), None);
        let mut off = rules.clone();
        off.worse_than_reference.enabled = false;
        assert!(
            evaluate(&with_reference((2.0, 0.0), (0.1, 100.0)), &off)
                .iter()
                .all(|f| f.rule != "worse_than_reference")
        );
    }
}
