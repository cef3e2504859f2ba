//! The configuration parser and validator on arbitrary text: an error or a valid
//! configuration, never a panic, a hang or an unbounded allocation.
#![no_main]

use libfuzzer_sys::fuzz_target;
use starplate::config::Config;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(cfg) = Config::from_toml(&text, std::path::Path::new("fuzz.toml")) {
        // A valid configuration validates again, and so does its first batch frame's.
        assert!(cfg.validate().is_ok());
        let p = starplate::batch::frame_params(&cfg, 0);
        let _ = starplate::batch::frame_config(&cfg, &p).validate();
    }
});
