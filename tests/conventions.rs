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
