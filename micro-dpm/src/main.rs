use std::process::ExitCode;

mod commands;

fn main() -> ExitCode {
    match commands::run::main() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("micro-dpm: {e:#}");
            ExitCode::from(2)
        }
    }
}
