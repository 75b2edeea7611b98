//! The model-card parser on arbitrary bytes: a typed error or a card within
//! the documented limits; never a panic. Each input is parsed as it is (the
//! seal refuses almost all) and sealed again (`seal_text`), so that the field
//! checks behind the seal are fuzzed too.
#![no_main]

use libfuzzer_sys::fuzz_target;
use nop_core::neural::{card::seal_text, ModelCard};

fn check(text: &str, path: &std::path::Path) {
    if let Ok(card) = ModelCard::parse(text, path) {
        assert!(card.case == 1 || card.case == 2);
        assert!(card.delay_steps <= nop_core::sim::config::limits::MAX_DELAY_STEPS);
    }
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let path = std::path::Path::new("fuzz.json");
    check(text, path);
    if let Ok(sealed) = seal_text(text, path) {
        check(&sealed, path);
    }
});
