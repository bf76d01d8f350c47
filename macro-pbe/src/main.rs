use std::process::ExitCode;

mod bench;
mod live;
mod run;

fn main() -> ExitCode {
    match run::main() {
        Ok(code) => code,
        Err(e) => {
            eprintln!(
                "macro-pbe: {}",
                schemas::terminal::message(&format!("{e:#}"))
            );
            ExitCode::from(2)
        }
    }
}
