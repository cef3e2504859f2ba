//! DESIGN.md §4 conventions, end to end: a star at x = 3.0, y = 5.0 lights the centre of
//! column 3, row 5 of the frame, which FITS calls pixel (4, 6).

use std::path::Path;

#[test]
fn pixel_convention_survives_render_and_fits() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("one.toml");
    std::fs::write(
        &cfg,
        "[frame]\nwidth_px = 16\nheight_px = 12\n[detector]\nshot_noise = false\nread_noise = false\nbackground_e_per_s = 0.0\n\
         [scene]\nkind = \"list\"\n[[scene.stars]]\nx_px = 3.0\ny_px = 5.0\nelectrons_e = 20000.0\nsigma_px = 0.8\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let backend = std::env::var("STARPLATE_CLI_BACKEND").unwrap_or_else(|_| "cpu".into());
    let r = std::process::Command::new(env!("CARGO_BIN_EXE_starplate"))
        .args(["render", "--backend", &backend, "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let mut f = fitsio::FitsFile::open(out.join("frame_0000.fits")).unwrap();
    let hdu = f.primary_hdu().unwrap();
    let data: Vec<u16> = hdu.read_image(&mut f).unwrap();
    let (imax, _) = data.iter().enumerate().max_by_key(|(_, &v)| v).unwrap();
    assert_eq!(
        (imax % 16, imax / 16),
        (3, 5),
        "brightest pixel (column, row)"
    );
    // cfitsio's own addressing: fitsio passes NAXIS1 (x) first and turns the 0-based range
    // 3..4 into cfitsio's 1-based fpixel 4; FITS pixel (4, 6) is starplate's (3, 5).
    let px: Vec<u16> = hdu.read_region(&mut f, &[&(3..4), &(5..6)]).unwrap();
    assert_eq!(px[0], data[imax]);
    // Symmetric neighbours: columns 2 and 4 of row 5 are equal.
    assert_eq!(data[5 * 16 + 2], data[5 * 16 + 4]);
    assert!(Path::new(&out.join("frame_0000_truth.csv")).exists());
}

#[test]
fn plate_right_and_up_are_image_right_and_up() {
    // A pinhole to the right of and above the axis (seen from the collimator) lands right of
    // and above (lower row than) the frame's centre; roll 0 puts east left and north up.
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("p.csv");
    std::fs::write(&csv, "x_mm,y_mm,v_mag\n10.0,5.0,4.0\n").unwrap();
    // The collimator without distortion: the axes alone (optics::geometry tests the rest).
    let text = format!(
        "[scene]\nkind = \"sky\"\n[plate]\nkind = \"csv\"\ncsv_path = \"{}\"\n\
         [optics.collimator]\ndistortion = {{ k1 = 0.0 }}\n",
        csv.display()
    );
    let cfg = starplate::config::Config::from_toml(&text, std::path::Path::new("t.toml")).unwrap();
    let s = &starplate::scene::build(&cfg.scene_spec()).unwrap()[0];
    let c = 0.5 * 2047.0;
    assert!(s.x_px > c && s.y_px < c, "({}, {})", s.x_px, s.y_px);
    // f_s/pitch · x/f_c px from the centre.
    let want = 53.6e3 / 5.5 * 10.0 / 1122.5;
    assert!((s.x_px - c - want).abs() < 1e-9 && (c - s.y_px - want / 2.0).abs() < 1e-9);
    use starplate::sky::pointing::{unit_vector, Attitude};
    let att = Attitude::from_ra_dec_roll(1.0, 0.2, 0.0);
    let east = att.project(unit_vector(1.001, 0.2)).unwrap();
    let north = att.project(unit_vector(1.0, 0.201)).unwrap();
    assert!(
        east.0 < 0.0 && north.1 < 0.0,
        "east {east:?} north {north:?}"
    );
}
