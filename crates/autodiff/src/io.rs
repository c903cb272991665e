//! Bounded reads of input files: only regular files (a FIFO would block forever, `/dev/zero`
//! never ends, a directory is no file), and no more than a stated number of bytes.

use std::io::{self, Read};
use std::path::Path;

/// Largest model or checkpoint file the loaders read (32 GiB).
pub const MAX_TENSOR_FILE_BYTES: u64 = 32 << 30;
/// Largest text file (config, JSON record, labels) the loaders read (256 MiB).
pub const MAX_TEXT_FILE_BYTES: u64 = 256 << 20;

/// The bytes of the regular file at `path` (symbolic links followed), refusing anything else
/// (FIFO, socket, device, directory) and files longer than `limit` bytes with
/// [`io::ErrorKind::InvalidInput`] and a message naming the cause.
pub fn read_regular_file(path: &Path, limit: u64) -> io::Result<Vec<u8>> {
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        let kind = if meta.is_dir() {
            "a directory"
        } else {
            "not a regular file (a FIFO, socket or device)"
        };
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{} is {kind}", path.display()),
        ));
    }
    let too_long = |n: u64| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "{} is {n} bytes or more, above the limit of {limit} bytes",
                path.display()
            ),
        )
    };
    if meta.len() > limit {
        return Err(too_long(meta.len()));
    }
    let file = std::fs::File::open(path)?;
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    file.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(too_long(bytes.len() as u64));
    }
    Ok(bytes)
}

/// [`read_regular_file`] as UTF-8 text (limit [`MAX_TEXT_FILE_BYTES`]).
pub fn read_text_file(path: &Path) -> io::Result<String> {
    let bytes = read_regular_file(path, MAX_TEXT_FILE_BYTES)?;
    String::from_utf8(bytes).map_err(|e| {
        io::Error::new(
            io::ErrorKind::InvalidData,
            format!("{} is not UTF-8 text: {e}", path.display()),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_a_regular_file_and_refuses_others_and_long_ones() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.txt");
        std::fs::write(&path, b"hello").unwrap();
        assert_eq!(read_regular_file(&path, 5).unwrap(), b"hello");
        assert_eq!(read_text_file(&path).unwrap(), "hello");
        let err = read_regular_file(&path, 4).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
        assert!(err.to_string().contains("above the limit"), "{err}");
        let err = read_regular_file(dir.path(), 100).unwrap_err();
        assert!(err.to_string().contains("a directory"), "{err}");
        #[cfg(unix)]
        {
            // Neither blocks: a device that never ends, and a FIFO with no writer.
            let err = read_regular_file(Path::new("/dev/zero"), 100).unwrap_err();
            assert!(err.to_string().contains("not a regular file"), "{err}");
            let fifo = dir.path().join("fifo");
            let ok = std::process::Command::new("mkfifo")
                .arg(&fifo)
                .status()
                .is_ok_and(|s| s.success());
            if ok {
                let err = read_regular_file(&fifo, 100).unwrap_err();
                assert!(err.to_string().contains("not a regular file"), "{err}");
            }
        }
    }
}
