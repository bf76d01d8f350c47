use std::process::ExitCode;

mod commands;

fn main() -> ExitCode {
    match commands::run::main() {
        Ok(code) => code,
        Err(e) => {
            eprintln!(
                "micro-dpm: {}",
                schemas::terminal::message(&format!("{e:#}"))
            );
            ExitCode::from(2)
        }
    }
}
