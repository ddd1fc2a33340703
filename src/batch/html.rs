//! `RUN_DIR/index.html`: one page over a batch, with no network: the flag counts, inline SVG
//! histograms, a per-category table and the table of cases, sortable and filterable (by
//! flag, category, status and text) in place. The view's state lives in the URL's hash
//! (`#sort=ratio&desc=1&flag=worse_than_input`), so a link reopens it and tests can set it.

use std::fmt::Write as _;
use std::path::Path;

use super::{BatchManifest, CaseReport, Status, Summary};

/// Escapes text for HTML.
pub(super) fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            _ => out.push(c),
        }
    }
    out
}

/// One row of the page's table, as its script reads it.
#[derive(serde::Serialize)]
struct Row<'a> {
    id: &'a str,
    category: String,
    origin: &'a str,
    status: Status,
    error: Option<&'a str>,
    flags: Vec<&'a str>,
    messages: Vec<String>,
    prior: Option<&'a str>,
    chosen: Option<usize>,
    closest: Option<usize>,
    plausibility: Option<f32>,
    /// Restored CD-ℓ2 ×10⁴ (m²).
    cd: Option<f64>,
    /// The scan's CD-ℓ2 ×10⁴.
    input_cd: Option<f64>,
    /// Restored over scan.
    ratio: Option<f64>,
    fscore: Option<f64>,
    depth: Option<f64>,
    contact: Option<f64>,
    /// The reference grasps' mean penetration depth on the same object.
    ref_depth: Option<f64>,
    displacement: Option<f64>,
    success: Option<f64>,
    seconds: f64,
    thumbs: Vec<String>,
    rrd: Option<String>,
    session: Option<String>,
}

fn row<'a>(r: &'a CaseReport, fallback_category: Option<&str>) -> Row<'a> {
    let f = &r.figures;
    let t = f.truth.as_ref();
    let has = |name: &str| r.files.iter().any(|x| x == name);
    let rel = |name: &str| format!("cases/{}/{name}", r.id);
    Row {
        id: &r.id,
        category: r
            .spec
            .category
            .clone()
            .or_else(|| fallback_category.map(str::to_owned))
            .unwrap_or_default(),
        origin: &r.spec.origin,
        status: r.status,
        error: r.error.as_ref().map(|e| e.message.as_str()),
        flags: r.flags.iter().map(|x| x.rule.as_str()).collect(),
        messages: r
            .flags
            .iter()
            .map(|x| format!("{} ({}): {}", x.rule, x.stage, x.message))
            .collect(),
        prior: f.prior.as_deref(),
        chosen: f.chosen,
        closest: t.and_then(|t| t.closest),
        plausibility: f.chosen.and_then(|c| f.plausibility.get(c).copied()),
        cd: t.and_then(|t| t.restored_cd_l2).map(|v| v * 1e4),
        input_cd: t.map(|t| t.input_cd_l2 * 1e4),
        ratio: t.and_then(|t| {
            t.restored_cd_l2
                .map(|v| v / t.input_cd_l2.max(f64::MIN_POSITIVE))
        }),
        fscore: t.and_then(|t| t.restored_fscore),
        depth: f.grasps.as_ref().map(|g| g.depth_cm),
        contact: f.grasps.as_ref().map(|g| g.contact_percent),
        ref_depth: f.reference.as_ref().map(|c| c.reference.depth_cm),
        displacement: f.grasps.as_ref().and_then(|g| g.displacement_cm),
        success: f.grasps.as_ref().and_then(|g| g.success_percent),
        seconds: r.seconds,
        thumbs: [
            "input.png",
            "restored.png",
            "grasp_best.png",
            "grasp_worst.png",
        ]
        .iter()
        .filter(|n| has(n))
        .map(|n| rel(n))
        .collect(),
        rrd: has("case.rrd").then(|| rel("case.rrd")),
        session: has("session.json").then(|| rel("session.json")),
    }
}

/// An inline SVG histogram of `values` (`bins` equal bins over their range; on a log10 axis
/// when `log`).
fn histogram(title: &str, values: &[f64], bins: usize, log: bool) -> String {
    let v: Vec<f64> = values
        .iter()
        .filter(|x| x.is_finite() && (!log || **x > 0.0))
        .map(|&x| if log { x.log10() } else { x })
        .collect();
    let (w, h, pad) = (320.0_f64, 140.0_f64, 24.0_f64);
    let mut s = format!(
        "<figure class=\"hist\"><figcaption>{}</figcaption><svg width=\"{w}\" height=\"{h}\" \
         viewBox=\"0 0 {w} {h}\" role=\"img\">",
        esc(title)
    );
    if v.is_empty() {
        s += "<text x=\"10\" y=\"70\">no values</text></svg></figure>";
        return s;
    }
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let span = if hi > lo { hi - lo } else { 1.0 };
    let mut counts = vec![0usize; bins];
    for x in &v {
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let b = (((x - lo) / span) * bins as f64).floor() as usize;
        counts[b.min(bins - 1)] += 1;
    }
    let max = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
    let bw = (w - 2.0 * pad) / bins as f64;
    for (i, c) in counts.iter().enumerate() {
        let bh = (h - 2.0 * pad) * (*c as f64) / max;
        let _ = write!(
            s,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{bh:.1}\" fill=\"#4c78a8\"><title>{c}</title></rect>",
            pad + i as f64 * bw + 1.0,
            h - pad - bh,
            (bw - 2.0).max(1.0)
        );
    }
    let label = |x: f64| {
        if log {
            format!("{:.3}", 10f64.powf(x))
        } else {
            format!("{x:.3}")
        }
    };
    let _ = write!(
        s,
        "<line x1=\"{pad}\" y1=\"{y}\" x2=\"{x2}\" y2=\"{y}\" stroke=\"#333\"/>\
         <text x=\"{pad}\" y=\"{ty}\" font-size=\"11\">{}</text>\
         <text x=\"{x2}\" y=\"{ty}\" font-size=\"11\" text-anchor=\"end\">{}</text>\
         <text x=\"{pad}\" y=\"14\" font-size=\"11\">n = {} (max bin {max})</text></svg></figure>",
        label(lo),
        label(hi),
        v.len(),
        y = h - pad,
        x2 = w - pad,
        ty = h - 8.0,
    );
    s
}

/// The page.
#[must_use]
#[allow(clippy::too_many_lines)] // one page, top to bottom
pub fn page(
    manifest: &BatchManifest,
    reports: &[CaseReport],
    summary: &Summary,
    run_dir: &Path,
) -> String {
    let fallback = manifest.params.category.as_deref();
    let rows: Vec<Row> = reports.iter().map(|r| row(r, fallback)).collect();
    let data = serde_json::to_string(&rows)
        .unwrap_or_else(|_| "[]".into())
        .replace("</", "<\\/");
    let mut s = String::new();
    s += "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\">\
          <title>TOSC batch report</title><style>";
    s += STYLE;
    s += "</style></head><body>";
    let _ = write!(
        s,
        "<h1>TOSC batch report</h1><p class=\"meta\">{} cases: {} ok, {} failed, {} timed \
         out{}; {} flagged. Pipeline seed {}, grasps {} per case. tosc {}.</p>",
        summary.cases,
        summary.ok,
        summary.failed,
        summary.timed_out,
        if summary.missing > 0 {
            format!(", {} not run (yet)", summary.missing)
        } else {
            String::new()
        },
        summary.flagged,
        manifest.params.pipeline.seed,
        manifest.params.grasps,
        esc(&manifest.tosc_version),
    );
    s += "<section id=\"flags\"><h2>Flags</h2><ul class=\"chips\">";
    if summary.flag_counts.is_empty() {
        s += "<li>none raised</li>";
    }
    for (rule, n) in &summary.flag_counts {
        let _ = write!(
            s,
            "<li><a href=\"#flag={}\" data-flag=\"{}\">{} <b>{n}</b></a></li>",
            esc(rule),
            esc(rule),
            esc(rule)
        );
    }
    s += "</ul></section><section id=\"plots\"><h2>Distributions</h2>";
    let vals = |f: &dyn Fn(&Row) -> Option<f64>| rows.iter().filter_map(f).collect::<Vec<f64>>();
    s += &histogram(
        "restored CD-ℓ2 over the scan's (log axis; < 1: completion helped)",
        &vals(&|r| r.ratio),
        12,
        true,
    );
    s += &histogram(
        "restored CD-ℓ2 ×10⁴ m² (log axis)",
        &vals(&|r| r.cd),
        12,
        true,
    );
    s += &histogram(
        "chosen candidate's plausibility",
        &vals(&|r| r.plausibility.map(f64::from)),
        10,
        false,
    );
    s += &histogram("seconds per case", &vals(&|r| Some(r.seconds)), 10, false);
    if rows.iter().any(|r| r.depth.is_some()) {
        s += &histogram(
            "grasp penetration depth, cm",
            &vals(&|r| r.depth),
            10,
            false,
        );
    }
    s += "</section><section id=\"categories\"><h2>Per category</h2><table class=\"cat\"><thead><tr>\
          <th>category</th><th>cases</th><th>failed</th><th>flagged</th>\
          <th>mean CD ×10⁴</th><th>mean ratio</th><th>worse than scan</th></tr></thead><tbody>";
    let mut cats: Vec<&str> = rows.iter().map(|r| r.category.as_str()).collect();
    cats.sort_unstable();
    cats.dedup();
    for c in cats {
        let rs: Vec<&Row> = rows.iter().filter(|r| r.category == c).collect();
        let mean = |f: &dyn Fn(&Row) -> Option<f64>| {
            let v: Vec<f64> = rs.iter().filter_map(|r| f(r)).collect();
            if v.is_empty() {
                "–".to_owned()
            } else {
                format!("{:.3}", v.iter().sum::<f64>() / v.len() as f64)
            }
        };
        let _ = write!(
            s,
            "<tr><td><a href=\"#category={}\">{}</a></td><td>{}</td><td>{}</td><td>{}</td>\
             <td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(c),
            esc(c),
            rs.len(),
            rs.iter().filter(|r| r.status != Status::Ok).count(),
            rs.iter().filter(|r| !r.flags.is_empty()).count(),
            mean(&|r| r.cd),
            mean(&|r| r.ratio),
            rs.iter()
                .filter(|r| r.ratio.is_some_and(|x| x > 1.0))
                .count(),
        );
    }
    s += "</tbody></table></section><section id=\"cases\"><h2>Cases</h2><form id=\"filters\">\
          <label>flag <select id=\"f-flag\"><option value=\"\">any</option><option value=\"*\">any flag</option>\
          <option value=\"-\">no flag</option>";
    for (rule, _) in &summary.flag_counts {
        let _ = write!(s, "<option value=\"{}\">{}</option>", esc(rule), esc(rule));
    }
    s += "</select></label> <label>category <select id=\"f-category\"><option value=\"\">any</option>";
    let mut cats: Vec<&str> = rows.iter().map(|r| r.category.as_str()).collect();
    cats.sort_unstable();
    cats.dedup();
    for c in cats {
        let _ = write!(s, "<option value=\"{}\">{}</option>", esc(c), esc(c));
    }
    s += "</select></label> <label>status <select id=\"f-status\"><option value=\"\">any</option>\
          <option>ok</option><option>failed</option><option>timed_out</option></select></label> \
          <label>text <input id=\"f-q\" type=\"search\" placeholder=\"id, prior, message\"></label> \
          <span id=\"shown\"></span></form><table id=\"table\"><thead><tr>";
    for (key, label, title) in COLUMNS {
        let _ = write!(
            s,
            "<th data-key=\"{key}\" title=\"{}\">{}</th>",
            esc(title),
            esc(label)
        );
    }
    s += "<th>thumbnails</th><th>open</th></tr></thead><tbody></tbody></table></section>";
    let _ = write!(
        s,
        "<footer>Written by <code>tosc batch</code> into {}. Open a case in the app, at \
         its first flagged stage, with <code>tosc view --batch . --case ID</code> in this \
         folder; replay it, every stage checked bit for bit, with <code>tosc replay \
         cases/ID/session.json</code>.</footer>",
        esc(&run_dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default())
    );
    let _ = write!(
        s,
        "<script id=\"data\" type=\"application/json\">{data}</script><script>{SCRIPT}</script></body></html>"
    );
    s.push('\n');
    s
}

/// Sortable columns: the row field, the header, its tooltip.
const COLUMNS: [(&str, &str, &str); 16] = [
    ("id", "case", "case id"),
    ("category", "category", "category prompt"),
    ("status", "status", "ok, failed or timed out"),
    ("nflags", "flags", "flags raised"),
    ("prior", "prior", "the prior that served"),
    ("chosen", "chosen", "restored candidate"),
    ("closest", "closest", "candidate closest to the truth"),
    (
        "plausibility",
        "plaus.",
        "chosen candidate's DAE plausibility",
    ),
    ("cd", "CD ×10⁴", "restored CD-ℓ2 to the truth, ×10⁴ m²"),
    ("ratio", "÷ scan", "restored CD-ℓ2 over the scan's"),
    ("fscore", "F@1cm", "restored F-Score at 1 cm"),
    ("depth", "pen. cm", "grasps' mean penetration depth"),
    ("contact", "contact %", "grasps in contact"),
    (
        "ref_depth",
        "ref. pen. cm",
        "the reference grasps' mean penetration depth on the same object",
    ),
    ("success", "success %", "six-direction simulated success"),
    ("seconds", "s", "wall time"),
];

const STYLE: &str = "body{font:14px system-ui,sans-serif;margin:1.5em;color:#222}\
h1{margin:0 0 .2em}.meta{color:#555}table{border-collapse:collapse}\
th,td{border-bottom:1px solid #ddd;padding:3px 6px;text-align:left;vertical-align:top}\
th[data-key]{cursor:pointer;user-select:none}th.sorted::after{content:' \\25B2'}\
th.sorted.desc::after{content:' \\25BC'}tr.failed td{background:#fdecea}\
tr.timed_out td{background:#fff4e5}.chips{list-style:none;padding:0;display:flex;flex-wrap:wrap;gap:6px}\
.chips li a{display:inline-block;background:#eef;border-radius:10px;padding:2px 8px;text-decoration:none}\
.flag{display:inline-block;background:#fde2b8;border-radius:8px;padding:0 5px;margin:1px;font-size:12px}\
img.t{width:96px;height:72px;border:1px solid #ccc;margin-right:2px}td.thumbs{white-space:nowrap}\
figure.hist{display:inline-block;margin:0 1em 1em 0}figcaption{font-size:12px;color:#444}\
#filters{margin:.5em 0}footer{margin-top:2em;color:#666;font-size:12px}";

/// The table's script: rows from the JSON block, state in the hash.
const SCRIPT: &str = r"(function(){
const rows=JSON.parse(document.getElementById('data').textContent);
rows.forEach(r=>{r.nflags=r.flags.length;});
const tbody=document.querySelector('#table tbody');
const el=id=>document.getElementById(id);
function state(){const s={sort:'id',desc:false,flag:'',category:'',status:'',q:''};
 const h=location.hash.replace(/^#/,'');
 h.split('&').filter(x=>x).forEach(kv=>{const i=kv.indexOf('=');const k=decodeURIComponent(i<0?kv:kv.slice(0,i));const v=i<0?'':decodeURIComponent(kv.slice(i+1));
  if(k==='desc')s.desc=v==='1';else if(k in s)s[k]=v;});return s;}
function setState(s){const parts=[];for(const k of ['sort','desc','flag','category','status','q']){
 const v=k==='desc'?(s.desc?'1':''):s[k];if(v!==''&&!(k==='sort'&&v==='id'))parts.push(k+'='+encodeURIComponent(v));}
 location.hash=parts.join('&');}
function fmt(v,d){if(v===null||v===undefined)return '–';if(typeof v==='number')return d===undefined?String(v):v.toFixed(d);return String(v);}
function cmp(a,b){const na=a===null||a===undefined,nb=b===null||b===undefined;if(na&&nb)return 0;if(na)return 1;if(nb)return -1;
 if(typeof a==='number'&&typeof b==='number')return a-b;return String(a).localeCompare(String(b));}
function render(){const s=state();
 el('f-flag').value=s.flag;el('f-category').value=s.category;el('f-status').value=s.status;el('f-q').value=s.q;
 const q=s.q.toLowerCase();
 let shown=rows.filter(r=>(s.flag===''||(s.flag==='*'?r.flags.length>0:s.flag==='-'?r.flags.length===0:r.flags.includes(s.flag)))
  &&(s.category===''||r.category===s.category)&&(s.status===''||r.status===s.status)
  &&(q===''||[r.id,r.prior||'',r.error||'',r.messages.join(' '),r.origin].join(' ').toLowerCase().includes(q)));
 shown.sort((a,b)=>{const c=cmp(a[s.sort],b[s.sort]);const n=c===0?cmp(a.id,b.id):c;return s.desc&&c!==0?-n:n;});
 document.querySelectorAll('th[data-key]').forEach(th=>{th.classList.toggle('sorted',th.dataset.key===s.sort);th.classList.toggle('desc',th.dataset.key===s.sort&&s.desc);});
 tbody.textContent='';
 for(const r of shown){const tr=document.createElement('tr');tr.dataset.id=r.id;tr.className=r.status;
  const cells=[r.id,r.category,r.status,null,r.prior,fmt(r.chosen),fmt(r.closest),fmt(r.plausibility,3),fmt(r.cd,3),fmt(r.ratio,2),fmt(r.fscore,3),fmt(r.depth,2),fmt(r.contact,0),fmt(r.ref_depth,2),fmt(r.success,0),fmt(r.seconds,1)];
  cells.forEach((c,i)=>{const td=document.createElement('td');
   if(i===3){r.flags.forEach((f,j)=>{const sp=document.createElement('span');sp.className='flag';sp.textContent=f;sp.title=r.messages[j];td.appendChild(sp);});}
   else{td.textContent=c===null||c===undefined?'–':c;}
   if(i===0){td.title=r.origin+(r.error?'\n'+r.error:'');}
   tr.appendChild(td);});
  const th=document.createElement('td');th.className='thumbs';for(const t of r.thumbs){const a=document.createElement('a');a.href=t;const im=document.createElement('img');im.className='t';im.loading='lazy';im.src=t;im.alt=t.split('/').pop();a.appendChild(im);th.appendChild(a);}tr.appendChild(th);
  const op=document.createElement('td');
  if(r.rrd){const a=document.createElement('a');a.href=r.rrd;a.textContent='case.rrd';op.appendChild(a);op.appendChild(document.createTextNode(' '));}
  if(r.session){const a=document.createElement('a');a.href=r.session;a.textContent='session';op.appendChild(a);
   const c=document.createElement('code');c.textContent=' tosc view --batch . --case '+r.id;c.title='opens the case in the app at its first flagged stage (run it in this folder)';op.appendChild(c);}
  tr.appendChild(op);tbody.appendChild(tr);}
 el('shown').textContent=shown.length+' of '+rows.length+' cases';}
document.querySelectorAll('th[data-key]').forEach(th=>th.addEventListener('click',()=>{const s=state();
 if(s.sort===th.dataset.key)s.desc=!s.desc;else{s.sort=th.dataset.key;s.desc=false;}setState(s);}));
for(const [id,k] of [['f-flag','flag'],['f-category','category'],['f-status','status'],['f-q','q']]){
 el(id).addEventListener(id==='f-q'?'input':'change',()=>{const s=state();s[k]=el(id).value;setState(s);});}
window.addEventListener('hashchange',render);render();})();";
