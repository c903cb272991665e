//! Standard output of the CLI: a closed pipe (`battle inspect F | head -1`) ends the output
//! quietly instead of panicking as `println!` does.

use std::io::{self, Write};

/// Writes `text` and a newline to stdout (see [`emit_to`]).
pub fn emit_line(text: &str) -> io::Result<()> {
    emit_to(&mut io::stdout().lock(), text)
}

/// Writes `text` and a newline to `w` and flushes; a broken pipe counts as success (the reader
/// has gone), any other error is returned.
pub fn emit_to(w: &mut impl Write, text: &str) -> io::Result<()> {
    match writeln!(w, "{text}").and_then(|()| w.flush()) {
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => Ok(()),
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A writer whose reader has gone, or that fails otherwise.
    struct Failing(io::ErrorKind);

    impl Write for Failing {
        fn write(&mut self, _: &[u8]) -> io::Result<usize> {
            Err(io::Error::from(self.0))
        }

        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_closed_pipe_is_quiet_and_other_errors_are_returned() {
        assert!(emit_to(&mut Failing(io::ErrorKind::BrokenPipe), "x").is_ok());
        let err = emit_to(&mut Failing(io::ErrorKind::StorageFull), "x").unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::StorageFull);
        let mut buf = Vec::new();
        emit_to(&mut buf, "line").unwrap();
        assert_eq!(buf, b"line\n");
    }
}
