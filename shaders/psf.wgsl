// The PSF atlas: pupil fields A·exp(i·2π·W·λ_ref/λ) of a batch of jobs (one per spectral
// band of one field node), and their polychromatic sums Σ gain_cb·|FFT_b|², fft-shifted, one a
// colour c (each colour its own run of `job_count` jobs, its own gains), into consecutive
// slots of the atlas. The FFT between them is `fft.wgsl`.
// CPU twin: `optics::pupil::sample_view` and `optics::psf::polychromatic_colours`.

struct Params {
    // Grid side, samples.
    n: u32,
    // First job of this batch, and how many.
    job_base: u32,
    job_count: u32,
    spider_count: u32,
    // Central obscuration over the aperture radius.
    obscuration: f32,
    // Half a vane's width over the aperture radius.
    spider_half_width: f32,
    // First vane's angle from +x, rad.
    spider_angle: f32,
    // Atlas slot the batch's sum goes to.
    out_slot: u32,
    // First row and column of the square the pupils lie in (the rest of the field buffer is
    // cleared by the host and stays zero).
    box_lo: u32,
    // Colours summed (1…MAX_COLOURS): colour c's gains are jobs job_base + c·job_count + b,
    // its sum goes to slot out_slot + c.
    colour_count: u32,
    _pad1: u32,
    _pad2: u32,
}

struct Job {
    // λ_ref/λ.
    scale: f32,
    // Pupil sample spacing over the aperture radius.
    step: f32,
    // Band weight / (Σ weights · n² · Σ|A|²): the band's PSF then sums to its weight share.
    gain: f32,
    // Sub-aperture radius over the outer pupil's.
    sub_scale: f32,
    // Sub-aperture centre in the outer pupil's normalised coordinates.
    sub_offset: vec2<f32>,
    own_first: u32,
    own_count: u32,
    outer_first: u32,
    outer_count: u32,
    _pad0: u32,
    _pad1: u32,
}

// One Zernike term: signed azimuthal order (negative: sin), and amplitude × Noll
// normalisation × radial coefficients, highest power of ρ² first (Horner), up to 8.
struct Term {
    m: i32,
    count: u32,
    _pad: vec2<u32>,
    c: array<vec4<f32>, 2>,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> jobs: array<Job>;
@group(0) @binding(2) var<storage, read> terms: array<Term>;
@group(0) @binding(3) var<storage, read_write> field: array<vec2<f32>>;
@group(0) @binding(4) var<storage, read_write> atlas: array<f32>;

const TAU: f32 = 6.283185307179586;
// Sub-samples per side on the aperture's edges (`optics::pupil::EDGE_SUBSAMPLES`).
const EDGE: u32 = 4u;

// Σ_j a_j·Z_j at (x, y) (units of the radius). ρ^|m|·cos(|m|θ) and ρ^|m|·sin(|m|θ) are the
// real and imaginary parts of (x + iy)^|m|: no trigonometry per sample.
fn zernike_sum(first: u32, count: u32, x_in: f32, y_in: f32) -> f32 {
    // ρ clamped to 1, as the CPU twin does.
    let r = length(vec2<f32>(x_in, y_in));
    let k = select(1.0, 1.0 / r, r > 1.0);
    let x = x_in * k;
    let y = y_in * k;
    let rho2 = x * x + y * y;
    var w = 0.0;
    for (var i = 0u; i < count; i++) {
        let t = terms[first + i];
        var acc = 0.0;
        for (var c = 0u; c < t.count; c++) {
            acc = acc * rho2 + t.c[c >> 2u][c & 3u];
        }
        var z = vec2<f32>(1.0, 0.0);
        for (var e = 0; e < abs(t.m); e++) {
            z = vec2<f32>(z.x * x - z.y * y, z.x * y + z.y * x);
        }
        if t.m > 0 {
            acc *= z.x;
        } else if t.m < 0 {
            acc *= z.y;
        }
        w += acc;
    }
    return w;
}

fn transmits(x: f32, y: f32) -> bool {
    let r2 = x * x + y * y;
    if r2 > 1.0 || r2 < p.obscuration * p.obscuration {
        return false;
    }
    for (var k = 0u; k < p.spider_count; k++) {
        let a = p.spider_angle + TAU * f32(k) / f32(p.spider_count);
        let c = cos(a);
        let s = sin(a);
        if x * c + y * s >= 0.0 && abs(-x * s + y * c) < p.spider_half_width {
            return false;
        }
    }
    return true;
}

// Transmitted fraction of the cell of side `cell` centred on (x, y) (units of the radius).
fn cell_fraction(x: f32, y: f32, cell: f32) -> f32 {
    let rho = length(vec2<f32>(x, y));
    let half_diag = cell * 0.70710678;
    if rho - half_diag > 1.0 {
        return 0.0;
    }
    let vanes = p.spider_count > 0u && p.spider_half_width > 0.0;
    if !vanes && rho + half_diag < 1.0 && rho - half_diag > p.obscuration {
        return 1.0;
    }
    var inside = 0u;
    for (var a = 0u; a < EDGE; a++) {
        for (var b = 0u; b < EDGE; b++) {
            let dx = ((f32(a) + 0.5) / f32(EDGE) - 0.5) * cell;
            let dy = ((f32(b) + 0.5) / f32(EDGE) - 0.5) * cell;
            if transmits(x + dx, y + dy) {
                inside += 1u;
            }
        }
    }
    return f32(inside) / f32(EDGE * EDGE);
}

@compute @workgroup_size(16, 16)
fn pupil(@builtin(global_invocation_id) gid_in: vec3<u32>) {
    let n = p.n;
    let gid = vec3<u32>(gid_in.x + p.box_lo, gid_in.y + p.box_lo, gid_in.z);
    if gid.x >= n - p.box_lo || gid.y >= n - p.box_lo {
        return;
    }
    let job = jobs[p.job_base + gid.z];
    let half = f32(n / 2u);
    let x = (f32(gid.x) - half) * job.step;
    let y = (f32(gid.y) - half) * job.step;
    let a = cell_fraction(x, y, job.step);
    var out = vec2<f32>(0.0, 0.0);
    if a > 0.0 {
        var w = zernike_sum(job.own_first, job.own_count, x, y);
        if job.outer_count > 0u {
            let o = job.sub_offset + job.sub_scale * vec2<f32>(x, y);
            w += zernike_sum(job.outer_first, job.outer_count, o.x, o.y);
        }
        // Whole waves drop out of the phase; fract keeps f32's argument small.
        let phase = TAU * fract(job.scale * w);
        out = a * vec2<f32>(cos(phase), sin(phase));
    }
    field[gid.z * n * n + gid.y * n + gid.x] = out;
}

// Colours an accumulation sums at most (`[optics.atlas] colour_temperatures_k`: 1–16).
const MAX_COLOURS: u32 = 16u;

@compute @workgroup_size(16, 16)
fn accumulate(@builtin(global_invocation_id) gid: vec3<u32>) {
    let n = p.n;
    if gid.x >= n || gid.y >= n {
        return;
    }
    // Output (row, col) holds frequency ((row + n/2) mod n, (col + n/2) mod n).
    let h = n / 2u;
    let src = ((gid.y + h) % n) * n + (gid.x + h) % n;
    // Each band's |FFT|² is read once and added to every colour's sum.
    var s: array<f32, MAX_COLOURS>;
    for (var k = 0u; k < p.job_count; k++) {
        let z = field[k * n * n + src];
        let e = dot(z, z);
        for (var c = 0u; c < p.colour_count; c++) {
            s[c] += jobs[p.job_base + c * p.job_count + k].gain * e;
        }
    }
    for (var c = 0u; c < p.colour_count; c++) {
        atlas[(p.out_slot + c) * n * n + gid.y * n + gid.x] = s[c];
    }
}
