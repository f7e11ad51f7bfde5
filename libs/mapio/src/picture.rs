//! Reading a map's or a world's picture within a stated bound: the size its header claims is
//! checked before anything is decoded, so a few bytes claiming a 20 000 × 20 000 image cost
//! nothing.

use std::path::Path;

use image::{DynamicImage, ImageDecoder, ImageReader, Limits};

use crate::MapIoError;

/// The most pixels a picture may have (a 400 m square floor at 5 cm per cell).
pub const MAX_PICTURE_PIXELS: u64 = 64_000_000;

/// The most its decoded form may take: 64 M pixels of 8-bit grey or RGBA fit, 16-bit RGBA up
/// to 32 M pixels.
pub const MAX_PICTURE_BYTES: u64 = 256 * 1024 * 1024;

/// Decodes the picture at `path` (PNG or PGM/PPM, told by its content), refusing one whose header
/// claims more than [`MAX_PICTURE_PIXELS`] or [`MAX_PICTURE_BYTES`] before decoding it.
pub fn read_picture(path: &Path) -> Result<DynamicImage, MapIoError> {
    let mut reader = ImageReader::open(path)
        .map_err(|err| MapIoError::io(path, err))?
        .with_guessed_format()
        .map_err(|err| MapIoError::io(path, err))?;
    let mut limits = Limits::default();
    limits.max_alloc = Some(MAX_PICTURE_BYTES);
    reader.limits(limits);
    let image_error = |source| MapIoError::Image {
        path: path.to_path_buf(),
        source,
    };
    let decoder = reader.into_decoder().map_err(image_error)?;
    let (width, height) = decoder.dimensions();
    let pixels = width as u64 * height as u64;
    if pixels > MAX_PICTURE_PIXELS || decoder.total_bytes() > MAX_PICTURE_BYTES {
        return Err(MapIoError::invalid(
            path,
            format!(
                "the picture is {width} x {height} ({:?}); at most {MAX_PICTURE_PIXELS} pixels and \
                 {} MiB decoded are read",
                decoder.color_type(),
                MAX_PICTURE_BYTES / (1024 * 1024)
            ),
        ));
    }
    DynamicImage::from_decoder(decoder).map_err(image_error)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tiny_file_claiming_a_huge_picture_is_refused_before_decoding() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("huge.pgm");
        // A 19-byte PGM header claiming 20 000 x 20 000 pixels: within the image crate's own
        // 512 MiB limit, so 400 MB used to be allocated before the data was found missing (and
        // a PNG of that size, a few hundred KB of zeros, decoded whole and became 1.6 GB RGBA).
        std::fs::write(&path, b"P5 20000 20000 255\n").unwrap();
        let err = read_picture(&path).unwrap_err().to_string();
        assert!(err.contains("20000 x 20000"), "{err}");
        let fine = dir.path().join("fine.pgm");
        let mut bytes = b"P5 3 2 255\n".to_vec();
        bytes.extend_from_slice(&[0, 100, 200, 255, 254, 1]);
        std::fs::write(&fine, bytes).unwrap();
        assert_eq!(read_picture(&fine).unwrap().width(), 3);
    }
}
