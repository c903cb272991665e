//! [`Frame`]: an RGB8 image, row-major from the top-left pixel.

use super::RenderError;

/// An 8-bit sRGB image: `pixels[3·(y·width + x) ..][..3]` is pixel `(x, y)`, `y = 0` the top row.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    width: u32,
    height: u32,
    pixels: Vec<u8>,
}

impl Frame {
    /// A `width`×`height` frame filled with `colour`.
    pub fn filled(width: u32, height: u32, colour: [u8; 3]) -> Self {
        let n = width as usize * height as usize;
        let mut pixels = Vec::with_capacity(3 * n);
        for _ in 0..n {
            pixels.extend_from_slice(&colour);
        }
        Self {
            width,
            height,
            pixels,
        }
    }

    /// A frame from raw row-major RGB bytes; fails unless `pixels.len() == 3·width·height`.
    pub fn from_rgb(width: u32, height: u32, pixels: Vec<u8>) -> Result<Self, RenderError> {
        let expected = 3 * width as usize * height as usize;
        if pixels.len() != expected {
            return Err(RenderError::FrameData {
                width,
                height,
                expected,
                got: pixels.len(),
            });
        }
        Ok(Self {
            width,
            height,
            pixels,
        })
    }

    /// Width (pixels).
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height (pixels).
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The row-major RGB bytes.
    pub fn pixels(&self) -> &[u8] {
        &self.pixels
    }

    /// Mutable row-major RGB bytes.
    pub fn pixels_mut(&mut self) -> &mut [u8] {
        &mut self.pixels
    }

    /// Pixel `(x, y)`; panics outside the image, like slice indexing.
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        assert!(
            x < self.width && y < self.height,
            "pixel ({x}, {y}) outside {}×{}",
            self.width,
            self.height
        );
        let i = 3 * (y as usize * self.width as usize + x as usize);
        [self.pixels[i], self.pixels[i + 1], self.pixels[i + 2]]
    }

    /// Resizes to `width`×`height` (contents unspecified until overwritten), reusing the buffer.
    pub(crate) fn resize(&mut self, width: u32, height: u32) {
        self.width = width;
        self.height = height;
        self.pixels.resize(3 * width as usize * height as usize, 0);
    }

    /// How many pixels differ from `other` in any channel (frames of the same size).
    pub fn count_differing(&self, other: &Frame) -> usize {
        self.pixels
            .chunks_exact(3)
            .zip(other.pixels.chunks_exact(3))
            .filter(|(a, b)| a != b)
            .count()
    }

    /// How many pixels are not exactly `colour`.
    pub fn count_not(&self, colour: [u8; 3]) -> usize {
        self.pixels.chunks_exact(3).filter(|p| *p != colour).count()
    }
}
