use std::process::ExitCode;

mod bench;
mod run;
mod snapshot;

fn main() -> ExitCode {
    match run::main() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("micro-dpm: {e:#}");
            ExitCode::from(2)
        }
    }
}
