//! The campaign's page: the curves against the measured ambiguity, what
//! each observation model got right and wrong on the same worlds and
//! seeds, and the worst worlds, each with its picture, the runs'
//! trajectories over it and the command that reruns it.

use std::fmt::Write;

use super::{Campaign, Row};
use crate::report::{CSS, escape};

/// One of the worst worlds: its row and the picture of its runs (or why
/// there is none).
pub struct WorstWorld<'a> {
    pub row: &'a Row,
    pub picture: Result<String, String>,
}

/// The whole page.
pub fn page(c: &Campaign, summary: &[String], curves: &str, worst: &[WorstWorld]) -> String {
    let mut h = String::new();
    let title = format!("enmbench campaign: {} ({})", c.family, c.kind.name());
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>{t}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<h1>{t}</h1>\n\
         <p class=\"note\">Directory <code>{dir}</code>: worlds {first} to {last} of the {family} \
         family, {seeds} seed(s) each, observation models {models}.</p>\n",
        t = escape(&title),
        dir = escape(&c.out.display().to_string()),
        first = c.first_seed,
        last = c.first_seed + c.worlds as u64 - 1,
        family = c.family,
        seeds = c.seeds,
        models = escape(
            &c.observations
                .iter()
                .map(|o| o.name())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    );
    h.push_str("<h2>Summary</h2>\n<ul>\n");
    for line in summary {
        let _ = writeln!(h, "<li>{}</li>", escape(line));
    }
    h.push_str("</ul>\n");
    let _ = writeln!(
        h,
        "<h2>Against the measured ambiguity</h2>\n<p class=\"note\">One point per world and \
         model, a line through the means at each ambiguity (look-alike places of the start, \
         see <code>enmbench world generate --help</code>).</p>\n<div class=\"plot\">{curves}</div>"
    );
    worst_section(&mut h, worst);
    h.push_str("</body>\n</html>\n");
    h
}

fn worst_section(h: &mut String, worst: &[WorstWorld]) {
    h.push_str(
        "<h2>Worst worlds</h2>\n<p class=\"note\">Each model's worst worlds: lowest success \
         first, then most false convergence. The picture shows every seed's estimate against \
         the ground truth over the world.</p>\n",
    );
    if worst.is_empty() {
        h.push_str("<p>No runs.</p>\n");
    }
    for w in worst {
        let r = w.row;
        let _ = writeln!(
            h,
            "<h3>{} · {}</h3>\n<p>{} look-alike place(s); success {:.0}%, false convergence \
             {:.0}% over {} seed(s). Rerun: <code>{}</code></p>",
            escape(&r.world),
            escape(&r.observation),
            r.ambiguity,
            100.0 * r.success_rate,
            100.0 * r.false_convergence_rate,
            r.seeds,
            escape(&r.rerun)
        );
        match &w.picture {
            Ok(svg) => {
                let _ = writeln!(h, "<div class=\"plot\">{svg}</div>");
            }
            Err(e) => {
                let _ = writeln!(h, "<p class=\"warn\">No picture: {}</p>", escape(e));
            }
        }
    }
}
