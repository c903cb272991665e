//! PNG and animated-GIF files of [`Frame`]s, written atomically, and readers for them.
//!
//! A writer fills a temporary file `.NAME.XXXXXX.tmp` in the destination's directory, fsyncs
//! it, renames it over the destination and fsyncs the directory: the destination is either the
//! old file or the complete new one, and a failure (or a dropped [`GifWriter`]) removes the
//! temporary file.

use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use tempfile::NamedTempFile;

use super::{Frame, RenderError};

/// NeuQuant speed of GIF palettes (1 best … 30 fastest; the gif crate's recommended 10). Frames
/// with at most 256 colours get an exact palette instead.
const GIF_QUANT_SPEED: i32 = 10;

/// Writes `frame` as an 8-bit RGB PNG at `path`, atomically.
pub fn write_png(path: impl AsRef<Path>, frame: &Frame) -> Result<PathBuf, RenderError> {
    let path = path.as_ref();
    check_png_size(frame)?;
    let mut tmp = temp_file(path)?;
    png_into(BufWriter::new(tmp.as_file_mut()), frame, path)?;
    persist(tmp, path)
}

/// The name in the errors of the in-memory encoders.
const IN_MEMORY: &str = "<in memory>";

/// `frame` as the bytes of an 8-bit RGB PNG (what [`write_png`] writes), e.g. to serve it.
pub fn encode_png(frame: &Frame) -> Result<Vec<u8>, RenderError> {
    check_png_size(frame)?;
    let mut out = Vec::new();
    png_into(&mut out, frame, Path::new(IN_MEMORY))?;
    Ok(out)
}

/// A PNG needs at least one pixel.
fn check_png_size(frame: &Frame) -> Result<(), RenderError> {
    if frame.width() == 0 || frame.height() == 0 {
        return Err(size_error("PNG", frame, "it has no pixels"));
    }
    Ok(())
}

/// Encodes `frame` as an 8-bit RGB PNG into `w`; errors name `dest`.
fn png_into<W: Write>(w: W, frame: &Frame, dest: &Path) -> Result<(), RenderError> {
    let encode_err = |e: png::EncodingError| RenderError::Encode {
        format: "PNG",
        path: dest.to_path_buf(),
        message: e.to_string(),
    };
    let mut encoder = png::Encoder::new(w, frame.width(), frame.height());
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(encode_err)?;
    writer
        .write_image_data(frame.pixels())
        .map_err(encode_err)?;
    writer.finish().map_err(encode_err)
}

/// `frames` as the bytes of an animated GIF looping forever, each frame shown for `delay_cs`
/// hundredths of a second (what [`GifWriter`] writes); the frames must share one size, and at
/// least one is needed.
pub fn encode_gif(frames: &[Frame], delay_cs: u16) -> Result<Vec<u8>, RenderError> {
    let dest = PathBuf::from(IN_MEMORY);
    let Some(first) = frames.first() else {
        return Err(RenderError::Encode {
            format: "GIF",
            path: dest,
            message: "no frames were added".into(),
        });
    };
    let (width, height) = (first.width(), first.height());
    let (Ok(w16), Ok(h16)) = (u16::try_from(width), u16::try_from(height)) else {
        return Err(size_error("GIF", first, "a side exceeds 65535 pixels"));
    };
    if width == 0 || height == 0 {
        return Err(size_error("GIF", first, "it has no pixels"));
    }
    let encode_err = encode_error(&dest);
    let mut out = Vec::new();
    {
        let mut encoder = gif::Encoder::new(&mut out, w16, h16, &[]).map_err(&encode_err)?;
        encoder
            .set_repeat(gif::Repeat::Infinite)
            .map_err(&encode_err)?;
        for frame in frames {
            if (frame.width(), frame.height()) != (width, height) {
                return Err(RenderError::FrameSize {
                    width,
                    height,
                    got_width: frame.width(),
                    got_height: frame.height(),
                });
            }
            let mut f = gif::Frame::from_rgb_speed(w16, h16, frame.pixels(), GIF_QUANT_SPEED);
            f.delay = delay_cs;
            encoder.write_frame(&f).map_err(&encode_err)?;
        }
    }
    Ok(out)
}

/// Reads an 8-bit RGB or RGBA PNG (alpha dropped) into a [`Frame`].
pub fn read_png(path: impl AsRef<Path>) -> Result<Frame, RenderError> {
    let path = path.as_ref();
    let file = File::open(path).map_err(io_error("open", path))?;
    let decode_err = |message: String| RenderError::Encode {
        format: "PNG",
        path: path.to_path_buf(),
        message,
    };
    let mut reader = png::Decoder::new(BufReader::new(file))
        .read_info()
        .map_err(|e| decode_err(e.to_string()))?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| decode_err("image too large".into()))?;
    let mut buf = vec![0; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| decode_err(e.to_string()))?;
    let channels = match (info.color_type, info.bit_depth) {
        (png::ColorType::Rgb, png::BitDepth::Eight) => 3,
        (png::ColorType::Rgba, png::BitDepth::Eight) => 4,
        (c, d) => return Err(decode_err(format!("{c:?} at {d:?} is not 8-bit RGB(A)"))),
    };
    let rgb: Vec<u8> = buf[..info.buffer_size()]
        .chunks_exact(channels)
        .flat_map(|p| [p[0], p[1], p[2]])
        .collect();
    Frame::from_rgb(info.width, info.height, rgb)
}

/// Reads every frame of a GIF as full RGB [`Frame`]s (each drawn over the previous one at its
/// offset), with each frame's delay in centiseconds.
pub fn read_gif(path: impl AsRef<Path>) -> Result<Vec<(Frame, u16)>, RenderError> {
    let path = path.as_ref();
    let file = File::open(path).map_err(io_error("open", path))?;
    let decode_err = |e: gif::DecodingError| RenderError::Encode {
        format: "GIF",
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::RGBA);
    let mut decoder = options
        .read_info(BufReader::new(file))
        .map_err(decode_err)?;
    let (w, h) = (u32::from(decoder.width()), u32::from(decoder.height()));
    let mut canvas = Frame::filled(w, h, [0; 3]);
    let mut out = Vec::new();
    while let Some(f) = decoder.read_next_frame().map_err(decode_err)? {
        let (left, top) = (u32::from(f.left), u32::from(f.top));
        for y in 0..u32::from(f.height) {
            for x in 0..u32::from(f.width) {
                let (cx, cy) = (left + x, top + y);
                let src = 4 * (y as usize * f.width as usize + x as usize);
                if cx >= w || cy >= h || f.buffer[src + 3] == 0 {
                    continue;
                }
                let dst = 3 * (cy as usize * w as usize + cx as usize);
                canvas.pixels_mut()[dst..dst + 3].copy_from_slice(&f.buffer[src..src + 3]);
            }
        }
        out.push((canvas.clone(), f.delay));
    }
    Ok(out)
}

/// An animated GIF (looping forever) written frame by frame into a temporary file and renamed
/// to its destination by [`finish`](Self::finish); dropping it unfinished leaves nothing behind.
/// Each frame gets its own palette (exact for at most 256 colours, NeuQuant otherwise).
pub struct GifWriter {
    encoder: gif::Encoder<BufWriter<NamedTempFile>>,
    dest: PathBuf,
    width: u32,
    height: u32,
    delay_cs: u16,
    frames: usize,
}

impl GifWriter {
    /// Starts a `width`×`height` GIF for `path` showing each frame for `delay_cs` hundredths of a
    /// second.
    pub fn create(
        path: impl AsRef<Path>,
        width: u32,
        height: u32,
        delay_cs: u16,
    ) -> Result<Self, RenderError> {
        let dest = path.as_ref().to_path_buf();
        let size = |reason| RenderError::ImageSize {
            format: "GIF",
            width,
            height,
            reason,
        };
        if width == 0 || height == 0 {
            return Err(size("it has no pixels"));
        }
        let (Ok(w16), Ok(h16)) = (u16::try_from(width), u16::try_from(height)) else {
            return Err(size("a side exceeds 65535 pixels"));
        };
        let tmp = temp_file(&dest)?;
        let encoder = {
            let encode_err = encode_error(&dest);
            let mut encoder =
                gif::Encoder::new(BufWriter::new(tmp), w16, h16, &[]).map_err(&encode_err)?;
            encoder
                .set_repeat(gif::Repeat::Infinite)
                .map_err(&encode_err)?;
            encoder
        };
        Ok(Self {
            encoder,
            dest,
            width,
            height,
            delay_cs,
            frames: 0,
        })
    }

    /// Appends `frame`, which must have the animation's size.
    pub fn add_frame(&mut self, frame: &Frame) -> Result<(), RenderError> {
        if (frame.width(), frame.height()) != (self.width, self.height) {
            return Err(RenderError::FrameSize {
                width: self.width,
                height: self.height,
                got_width: frame.width(),
                got_height: frame.height(),
            });
        }
        let mut f = gif::Frame::from_rgb_speed(
            self.width as u16,
            self.height as u16,
            frame.pixels(),
            GIF_QUANT_SPEED,
        );
        f.delay = self.delay_cs;
        self.encoder
            .write_frame(&f)
            .map_err(encode_error(&self.dest))?;
        self.frames += 1;
        Ok(())
    }

    /// Frames added so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Writes the trailer and moves the file to its destination; at least one frame is needed.
    pub fn finish(self) -> Result<PathBuf, RenderError> {
        if self.frames == 0 {
            return Err(RenderError::Encode {
                format: "GIF",
                path: self.dest,
                message: "no frames were added".into(),
            });
        }
        let dest = self.dest;
        let buffered = self.encoder.into_inner().map_err(encode_error(&dest))?;
        let tmp = buffered
            .into_inner()
            .map_err(|e| io_error("write", &dest)(e.into_error()))?;
        persist(tmp, &dest)
    }
}

fn size_error(format: &'static str, frame: &Frame, reason: &'static str) -> RenderError {
    RenderError::ImageSize {
        format,
        width: frame.width(),
        height: frame.height(),
        reason,
    }
}

fn encode_error(path: &Path) -> impl Fn(gif::EncodingError) -> RenderError + '_ {
    move |e| RenderError::Encode {
        format: "GIF",
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn io_error(action: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> RenderError {
    let path = path.to_path_buf();
    move |source| RenderError::Io {
        action,
        path,
        source,
    }
}

/// The directory `path` is written in (`.` for a bare file name).
fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// A temporary file `.NAME.XXXXXX.tmp` beside `path` (mode 0644 on Unix).
fn temp_file(path: &Path) -> Result<NamedTempFile, RenderError> {
    let name = path
        .file_name()
        .ok_or_else(|| RenderError::Io {
            action: "write",
            path: path.to_path_buf(),
            source: std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "the path does not name a file",
            ),
        })?
        .to_string_lossy()
        .into_owned();
    let dir = parent_dir(path);
    let prefix = format!(".{name}.");
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".tmp");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o644));
    }
    builder
        .tempfile_in(dir)
        .map_err(io_error("create a temporary file in", dir))
}

/// Flushes and fsyncs `tmp`, renames it to `dest` and fsyncs the directory.
fn persist(mut tmp: NamedTempFile, dest: &Path) -> Result<PathBuf, RenderError> {
    tmp.flush().map_err(io_error("write", dest))?;
    tmp.as_file().sync_all().map_err(io_error("sync", dest))?;
    tmp.persist(dest)
        .map_err(|e| io_error("rename a temporary file to", dest)(e.error))?;
    #[cfg(unix)]
    {
        let dir = parent_dir(dest);
        File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(io_error("sync", dir))?;
    }
    Ok(dest.to_path_buf())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn in_memory_encoders_give_the_files_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let frames: Vec<Frame> = (0..3u8)
            .map(|i| Frame::filled(8, 6, [10 * i, 200, 30]))
            .collect();
        let gif = dir.path().join("a.gif");
        let mut w = GifWriter::create(&gif, 8, 6, 4).unwrap();
        for f in &frames {
            w.add_frame(f).unwrap();
        }
        w.finish().unwrap();
        assert_eq!(
            encode_gif(&frames, 4).unwrap(),
            std::fs::read(&gif).unwrap()
        );
        let png = dir.path().join("a.png");
        write_png(&png, &frames[1]).unwrap();
        assert_eq!(
            encode_png(&frames[1]).unwrap(),
            std::fs::read(&png).unwrap()
        );
        assert!(encode_gif(&[], 4).is_err());
        let mixed = [frames[0].clone(), Frame::filled(4, 4, [0; 3])];
        assert!(matches!(
            encode_gif(&mixed, 4),
            Err(RenderError::FrameSize { .. })
        ));
        assert!(encode_png(&Frame::filled(0, 0, [0; 3])).is_err());
    }
}
