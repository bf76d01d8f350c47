//! Text for the terminal. A path, a scene name or a recorded string can hold
//! control characters (an escape sequence that recolours or retitles the
//! terminal, a bell); they are shown escaped, never sent raw.

use std::path::Path;

/// `s` with every control character escaped (`\u{1b}`, `\n`, `\t`): for one
/// name on one line (a path, a key).
pub fn shown(s: &str) -> String {
    escape_except(s, |_| false)
}

/// A path for a message: lossy where it is not UTF-8, control characters
/// escaped.
pub fn shown_path(p: &Path) -> String {
    shown(&p.to_string_lossy())
}

/// A whole message (an error and its causes): control characters escaped
/// except line ends and tabs, which the program's own messages use.
pub fn message(s: &str) -> String {
    escape_except(s, |c| c == '\n' || c == '\t')
}

fn escape_except(s: &str, keep: impl Fn(char) -> bool) -> String {
    if !s.chars().any(|c| c.is_control() && !keep(c)) {
        return s.to_string();
    }
    s.chars()
        .map(|c| {
            if c.is_control() && !keep(c) {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_and_bells_are_shown_not_sent() {
        let raw = "p/esc\u{1b}[31m\u{7}";
        assert_eq!(shown(raw), "p/esc\\u{1b}[31m\\u{7}");
        assert_eq!(shown_path(Path::new("a\nb")), "a\\nb");
        // a message keeps its own line ends and tabs, nothing else raw
        assert_eq!(
            message("cannot read a\u{1b}]0;x\u{7}:\n\tcause"),
            "cannot read a\\u{1b}]0;x\\u{7}:\n\tcause"
        );
        assert_eq!(shown("plain ünïcode η"), "plain ünïcode η");
    }
}
