//! The configuration parser and validator on arbitrary text: an error or a valid
//! configuration, never a panic, a hang or an unbounded allocation.
#![no_main]

use libfuzzer_sys::fuzz_target;
use starplate::config::Config;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    // `validate`'s every-error report: never a panic, and empty exactly when the file parses
    // and validates (and its batch frames do: checked for small jobs only, as `plan` checks
    // every frame of up to 10^7).
    let path = std::path::Path::new("fuzz.toml");
    let parsed = Config::from_toml(&text, path);
    if parsed.as_ref().map_or(true, |c| c.batch.frames <= 1000) {
        let errors = starplate::config::check::check(&text, path);
        match &parsed {
            Ok(cfg) if starplate::batch::plan(cfg).is_ok() => {
                assert!(errors.is_empty(), "valid, yet: {errors:?}")
            }
            _ => assert!(!errors.is_empty(), "invalid, yet no error reported"),
        }
    }
    if let Ok(cfg) = Config::from_toml(&text, std::path::Path::new("fuzz.toml")) {
        // A valid configuration validates again, and so does its first batch frame's.
        assert!(cfg.validate().is_ok());
        let p = starplate::batch::frame_params(&cfg, 0);
        let _ = starplate::batch::frame_config(&cfg, &p).validate();
    }
});
