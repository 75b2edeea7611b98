//! The model-card parser on arbitrary bytes: a typed error or a card within
//! the documented limits; never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(card) = nop_core::neural::ModelCard::parse(text, std::path::Path::new("fuzz.json")) {
        assert!(card.case == 1 || card.case == 2);
        assert!(card.delay_steps <= nop_core::sim::config::limits::MAX_DELAY_STEPS);
    }
});
