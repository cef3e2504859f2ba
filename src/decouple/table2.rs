//! The paper's Table 2 (thermal deformation rates, ″/°C; DESIGN.md §3) recomputed from its
//! inputs: decoupled = flange − mounting, its difference to the "ideal" row, the paper's
//! "within 0.02 ″/°C" claim cell by cell, and the "12 %" improvement, with each erratum.

use serde::Serialize;

use crate::text::edit_distance;

/// Temperature ranges of the table.
pub const RANGES: [&str; 2] = ["-25..20", "20..60"];
/// Axes.
pub const AXES: [&str; 3] = ["x", "y", "z"];
/// Mounting-surface (prism A) rates, ″/°C, [range][axis].
pub const MOUNTING: [[f64; 3]; 2] = [
    [-0.072410325, -0.047455354, -0.055023665],
    [0.000081819, 0.010431996, -0.00572737],
];
/// Flange (prism B) rates.
pub const FLANGE: [[f64; 3]; 2] = [
    [-0.184707694, 0.000204549, -0.221526503],
    [0.026386813, -0.142161514, 0.0462637159],
];
/// The paper's "ideal" rates.
pub const IDEAL: [[f64; 3]; 2] = [
    [-0.128865833, -0.059728291, -0.174889345],
    [0.02515952, 0.147888884, 0.064864912],
];
/// The paper's claimed agreement, ″/°C.
pub const CLAIM_ARCSEC_PER_C: f64 = 0.02;
/// The paper's claimed improvement, %.
pub const CLAIMED_IMPROVEMENT_PERCENT: f64 = 12.0;
/// The text's "maximum variation" figures, [range][axis] (to compare with flange − mounting).
pub const TEXT_MAX_VARIATION: [[f64; 3]; 2] =
    [[-0.1122, -0.0476, -0.01565], [0.2638, 0.1317, 0.0472]];

/// One cell of the table (JSON contract keys).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Row {
    /// `-25..20` or `20..60`.
    pub range: &'static str,
    /// `x`, `y` or `z`.
    pub axis: &'static str,
    /// Mounting rate, ″/°C.
    pub mounting: f64,
    /// Flange rate.
    pub flange: f64,
    /// Ideal rate.
    pub ideal: f64,
    /// flange − mounting.
    pub decoupled: f64,
    /// decoupled − ideal.
    pub delta_to_ideal: f64,
    /// |delta_to_ideal| ≤ 0.02.
    pub within_0_02: bool,
}

/// What one of the text's "maximum variation" figures is, found from the table's own numbers.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TextFigure {
    /// `-25..20` or `20..60`.
    pub range: &'static str,
    /// `x`, `y` or `z`.
    pub axis: &'static str,
    /// The figure as printed, ″/°C.
    pub text: f64,
    /// flange − mounting, ″/°C (what the figure should be).
    pub flange_minus_mounting: f64,
    /// What the figure is: `flange − mounting`, `−(flange − mounting)`, `flange × 10`,
    /// `−(flange + mounting)`, `mistyped digits` or `unexplained`.
    pub explanation: &'static str,
    /// The arithmetic behind the explanation, in words and numbers.
    pub arithmetic: String,
}

/// The recomputed table.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Table2 {
    /// Six cells.
    pub rows: Vec<Row>,
    /// The text's six "maximum variation" figures, each explained from the table's numbers.
    pub text_figures: Vec<TextFigure>,
    /// 100·(1 − Σ|decoupled − ideal| / Σ|flange − ideal|): how much closer to "ideal" the
    /// decoupled rates are than the raw flange rates.
    pub improvement_percent: f64,
    /// The same with the sign of the "ideal" Y rates flipped (the sign erratum).
    pub improvement_percent_y_sign_flipped: f64,
    /// Every discrepancy found, in words.
    pub errata: Vec<String>,
}

/// The text's figure of range `r`, axis `a`, explained: the first of the candidates (each a
/// value computed from the table) that it equals to its four printed decimals (|Δ| < 1e-4,
/// truncation or rounding), else a figure within two digit edits of flange − mounting, else
/// unexplained.
pub fn explain_text_figure(r: usize, a: usize) -> TextFigure {
    let (f, m, text) = (FLANGE[r][a], MOUNTING[r][a], TEXT_MAX_VARIATION[r][a]);
    let d = f - m;
    let candidates: [(&'static str, f64, String); 4] = [
        ("flange − mounting", d, format!("{f} − ({m}) = {d:.6}")),
        (
            "−(flange − mounting)",
            -d,
            format!("−({f} − ({m})) = {:.6}: the whole value's sign flipped", -d),
        ),
        (
            "flange × 10",
            10.0 * f,
            format!(
                "the flange rate {f} with its decimal point slipped one place ({:.6}); flange − mounting is {d:.6}",
                10.0 * f
            ),
        ),
        (
            "−(flange + mounting)",
            -(f + m),
            format!(
                "−({f} + ({m})) = {:.6}: flange − mounting with the flange's sign flipped (a misprint of the flange entry?); with it, the cell is {:.4} from ideal {}",
                -(f + m),
                (-(f + m) - IDEAL[r][a]).abs(),
                IDEAL[r][a]
            ),
        ),
    ];
    let (explanation, arithmetic) = candidates
        .iter()
        .find(|(_, v, _)| (text - v).abs() < 1e-4)
        .map(|(e, _, w)| (*e, w.clone()))
        .unwrap_or_else(|| {
            let printed = format!("{d:.4}");
            let edits = edit_distance(&printed, &format!("{text}"));
            if edits <= 2 {
                (
                    "mistyped digits",
                    format!("{text} is {printed} (flange − mounting) with {edits} digit edits"),
                )
            } else {
                (
                    "unexplained",
                    format!("{text} against flange − mounting = {d:.6}: no simple slip gives it"),
                )
            }
        });
    TextFigure {
        range: RANGES[r],
        axis: AXES[a],
        text,
        flange_minus_mounting: d,
        explanation,
        arithmetic,
    }
}

fn improvement(ideal: impl Fn(usize, usize) -> f64) -> f64 {
    let (mut raw, mut dec) = (0.0, 0.0);
    for r in 0..2 {
        for a in 0..3 {
            raw += (FLANGE[r][a] - ideal(r, a)).abs();
            dec += (FLANGE[r][a] - MOUNTING[r][a] - ideal(r, a)).abs();
        }
    }
    100.0 * (1.0 - dec / raw)
}

/// Recomputes Table 2.
pub fn table2() -> Table2 {
    let mut rows = Vec::new();
    let mut errata = Vec::new();
    for r in 0..2 {
        for a in 0..3 {
            let d = FLANGE[r][a] - MOUNTING[r][a];
            let delta = d - IDEAL[r][a];
            let within = delta.abs() <= CLAIM_ARCSEC_PER_C;
            if !within {
                errata.push(format!(
                    "range {}, axis {}: decoupled {:.4} differs from ideal {:.4} by {:.4} ″/°C, beyond the claimed 0.02",
                    RANGES[r], AXES[a], d, IDEAL[r][a], delta
                ));
            }
            if d.signum() != IDEAL[r][a].signum() {
                errata.push(format!(
                    "range {}, axis {}: decoupled {:.4} and ideal {:.4} have opposite signs",
                    RANGES[r], AXES[a], d, IDEAL[r][a]
                ));
            }
            let text = explain_text_figure(r, a);
            if text.explanation != "flange − mounting" {
                errata.push(format!(
                    "range {}, axis {}: the text's maximum variation {} is {}: {}",
                    RANGES[r], AXES[a], text.text, text.explanation, text.arithmetic
                ));
            }
            rows.push(Row {
                range: RANGES[r],
                axis: AXES[a],
                mounting: MOUNTING[r][a],
                flange: FLANGE[r][a],
                ideal: IDEAL[r][a],
                decoupled: d,
                delta_to_ideal: delta,
                within_0_02: within,
            });
        }
    }
    let improvement_percent = improvement(|r, a| IDEAL[r][a]);
    let flipped = improvement(|r, a| if a == 1 { -IDEAL[r][a] } else { IDEAL[r][a] });
    if (improvement_percent - CLAIMED_IMPROVEMENT_PERCENT).abs() > 1.0 {
        errata.push(format!(
            "the claimed {CLAIMED_IMPROVEMENT_PERCENT} % improvement is not reproduced: Σ|decoupled − ideal| is {improvement_percent:.1} % below Σ|flange − ideal| ({flipped:.1} % with the ideal Y signs flipped)"
        ));
    }
    Table2 {
        rows,
        text_figures: (0..6).map(|k| explain_text_figure(k / 3, k % 3)).collect(),
        improvement_percent,
        improvement_percent_y_sign_flipped: flipped,
        errata,
    }
}

/// The table as markdown.
pub fn markdown(t: &Table2) -> String {
    let mut s = String::from("| range | axis | mounting | flange | ideal | decoupled | decoupled − ideal | within 0.02 |\n|---|---|---|---|---|---|---|---|\n");
    for r in &t.rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.4} | {:+.4} | {} |\n",
            r.range,
            r.axis,
            r.mounting,
            r.flange,
            r.ideal,
            r.decoupled,
            r.delta_to_ideal,
            if r.within_0_02 { "yes" } else { "no" }
        ));
    }
    s.push_str(&format!(
        "\nImprovement (100·(1 − Σ|decoupled − ideal| / Σ|flange − ideal|)): {:.1} % (paper: 12 %); with the ideal Y signs flipped: {:.1} %.\n\nErrata:\n",
        t.improvement_percent, t.improvement_percent_y_sign_flipped
    ));
    for e in &t.errata {
        s.push_str(&format!("- {e}\n"));
    }
    s.push_str("\nThe text's \"maximum variation\" figures:\n\n| range | axis | text | flange − mounting | what it is | arithmetic |\n|---|---|---|---|---|---|\n");
    for f in &t.text_figures {
        s.push_str(&format!(
            "| {} | {} | {} | {:.4} | {} | {} |\n",
            f.range, f.axis, f.text, f.flange_minus_mounting, f.explanation, f.arithmetic
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decoupled_rates_are_design_md_section_3s() {
        let t = table2();
        let want = [-0.1123, 0.0477, -0.1665, 0.0263, -0.1526, 0.0520];
        for (r, w) in t.rows.iter().zip(want) {
            assert!((r.decoupled - w).abs() < 5e-5, "{r:?} vs {w}");
        }
        // The claim holds on four cells of six: Y fails in both ranges (the sign erratum).
        let fails: Vec<_> = t
            .rows
            .iter()
            .filter(|r| !r.within_0_02)
            .map(|r| (r.range, r.axis))
            .collect();
        assert_eq!(fails, [("-25..20", "y"), ("20..60", "y")]);
        // The text's typos are found: −0.01565 for −0.1665 and 0.2638 for 0.0263, and the Y
        // figures whose sign differs.
        let all = t.errata.join("\n");
        assert!(all.contains("-0.01565") && all.contains("0.2638"), "{all}");
        assert!(
            (t.improvement_percent - 5.39).abs() < 0.01,
            "{}",
            t.improvement_percent
        );
    }

    #[test]
    fn each_text_figure_is_explained_by_the_tables_own_numbers() {
        let e: Vec<&str> = table2()
            .text_figures
            .iter()
            .map(|f| f.explanation)
            .collect();
        assert_eq!(
            e,
            [
                "flange − mounting",    // −0.1122: −0.112297 truncated
                "−(flange − mounting)", // −0.0476: +0.047660 with its sign flipped
                "mistyped digits",      // −0.01565 for −0.1665
                "flange × 10",          // 0.2638: the flange's 0.026387, not 0.026305
                "−(flange + mounting)", // 0.1317: exactly, the flange's Y sign misprinted
                "unexplained",          // 0.0472 against 0.0520
            ]
        );
        // 0.2638 is the flange rate slipped, not flange − mounting slipped (0.2630).
        let x = explain_text_figure(1, 0);
        assert!((10.0 * FLANGE[1][0] - 0.2638).abs() < 1e-4);
        assert!((10.0 * x.flange_minus_mounting - 0.2638).abs() > 5e-4);
        // With the 20–60 °C flange Y sign fixed, the cell is 0.0162 from ideal.
        let y = explain_text_figure(1, 1);
        assert!(y.arithmetic.contains("0.0162"), "{}", y.arithmetic);
        // Self-test: a figure nothing explains is called so.
        assert_eq!(edit_distance("0.0520", "0.0472"), 3);
    }
}
