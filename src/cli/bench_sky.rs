//! `starplate bench sky`: catalogue load time and 12°×12° field-query time.

use std::time::Instant;

use anyhow::Result;
use clap::Args;
use serde::Serialize;
use starplate::benchmark::median;
use starplate::model::rng::{draw, uniform_open01, Counter, Purpose};
use starplate::sky::catalog::Catalog;
use starplate::sky::field_query::{query, query_brute_force, FieldParams};
use starplate::sky::pointing::Attitude;

/// Arguments of `bench sky`.
#[derive(Args, Debug)]
pub struct BenchSkyArgs {
    /// Random pointings (uniform on the sphere).
    #[arg(long, default_value_t = 1000)]
    pub pointings: u32,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Report {
    catalog_stars: usize,
    load_ms: f64,
    pointings: u32,
    field_deg: f64,
    v_limit: f64,
    mean_stars_per_field: f64,
    query_us_median: f64,
    query_us_max: f64,
    brute_force_us_median: f64,
}

/// Runs `bench sky`.
pub fn run(a: &BenchSkyArgs) -> Result<()> {
    let mut loads = Vec::new();
    let mut cat = None;
    for _ in 0..5 {
        let t = Instant::now();
        cat = Some(Catalog::embedded());
        loads.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let cat = cat.expect("loaded");
    let p = FieldParams {
        v_limit: 8.5,
        ..Default::default()
    };
    let n = a.pointings.max(1);
    let (mut tq, mut tb, mut count) = (Vec::new(), Vec::new(), 0usize);
    for k in 0..n {
        let r = draw(1, Counter::new(Purpose::Scene, k).with_draw(50));
        let att = Attitude::from_ra_dec_roll(
            uniform_open01(r[0]) * std::f64::consts::TAU,
            (2.0 * uniform_open01(r[1]) - 1.0).asin(),
            uniform_open01(r[2]) * std::f64::consts::TAU,
        );
        let t = Instant::now();
        let s = query(&cat, &att, &p);
        tq.push(t.elapsed().as_secs_f64() * 1e6);
        count += s.len();
        if k < 50 {
            let t = Instant::now();
            std::hint::black_box(query_brute_force(&cat, &att, &p));
            tb.push(t.elapsed().as_secs_f64() * 1e6);
        }
    }
    let r = Report {
        catalog_stars: cat.stars().len(),
        load_ms: median(loads),
        pointings: n,
        field_deg: 12.0,
        v_limit: p.v_limit,
        mean_stars_per_field: count as f64 / f64::from(n),
        query_us_median: median(tq.clone()),
        query_us_max: tq.iter().copied().fold(0.0, f64::max),
        brute_force_us_median: median(tb),
    };
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!(
            "catalogue: {} stars, load {:.1} ms (median of 5)\nfield query 12°×12°, V ≤ {}: {:.1} stars/field, median {:.1} µs, max {:.1} µs over {} pointings (brute force {:.0} µs)",
            r.catalog_stars, r.load_ms, r.v_limit, r.mean_stars_per_field, r.query_us_median, r.query_us_max, r.pointings, r.brute_force_us_median
        );
    }
    Ok(())
}
