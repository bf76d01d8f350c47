//! What the three binaries' command lines share.

/// Every argument of `cmd` and its subcommands, at any depth, that has no
/// help text (`command subcommand <ARG>` or `… --flag`), for a test that
/// each binary's `--help` describes everything it takes.
pub fn undocumented(cmd: &clap::Command) -> Vec<String> {
    let mut out = Vec::new();
    walk(cmd, cmd.get_name(), &mut out);
    out
}

fn walk(cmd: &clap::Command, path: &str, out: &mut Vec<String>) {
    for arg in cmd.get_arguments() {
        let id = arg.get_id().as_str();
        if id == "help" || id == "version" {
            continue;
        }
        if arg.get_help().is_none() && arg.get_long_help().is_none() {
            let name = match arg.get_long() {
                Some(long) => format!("--{long}"),
                None => format!("<{}>", id.to_uppercase()),
            };
            out.push(format!("{path} {name}"));
        }
    }
    for sub in cmd.get_subcommands() {
        if sub.get_name() == "help" {
            continue;
        }
        if sub.get_about().is_none() {
            out.push(format!("{path} {} (the subcommand itself)", sub.get_name()));
        }
        walk(sub, &format!("{path} {}", sub.get_name()), out);
    }
}

/// A test, in the binary crate that names its `clap::Parser` here, that
/// every argument and subcommand it takes has a help text:
/// `schemas::every_argument_has_help!(Cli);` beside `struct Cli`.
#[macro_export]
macro_rules! every_argument_has_help {
    ($cli:ident) => {
        #[cfg(test)]
        mod cli_help {
            #[test]
            fn every_argument_and_subcommand_has_a_description() {
                use clap::CommandFactory;
                super::$cli::command().debug_assert();
                let missing = $crate::cli::undocumented(&super::$cli::command());
                assert!(missing.is_empty(), "without help text: {missing:#?}");
            }
        }
    };
}
