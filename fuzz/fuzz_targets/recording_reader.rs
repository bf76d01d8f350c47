//! Any bytes given as a recording: an error or a recording, never a panic
//! or an abort; `recover` on them too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = std::path::Path::new("fuzz.mcap");
    if let Ok(rec) = schemas::reader::Recording::from_bytes(path, data) {
        let _ = rec.messages(schemas::topics::STATS);
    }
    if let Ok((kept, _)) = schemas::reader::salvage(data) {
        let _ = schemas::reader::Recording::from_bytes(path, &kept);
    }
});
