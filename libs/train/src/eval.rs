//! Accuracy, per-class precision and recall, and the confusion matrix (rows are the truth,
//! columns the prediction), as text, JSON and a PNG picture.

use std::path::Path;

use font8x8::{UnicodeFonts, BASIC_FONTS};
use image::{Rgb, RgbImage};
use serde::Serialize;

use crate::TrainError;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassScore {
    pub class: String,
    /// Clips of this class in the data.
    pub support: usize,
    pub precision: f64,
    pub recall: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    pub classes: Vec<String>,
    /// `confusion[truth][predicted]`.
    pub confusion: Vec<Vec<usize>>,
    pub accuracy: f64,
    pub per_class: Vec<ClassScore>,
    pub total: usize,
    pub correct: usize,
}

impl Evaluation {
    /// From (truth, predicted) pairs of class indices.
    pub fn from_pairs(classes: &[String], pairs: &[(usize, usize)]) -> Self {
        let n = classes.len();
        let mut confusion = vec![vec![0usize; n]; n];
        for &(truth, predicted) in pairs {
            if truth < n && predicted < n {
                confusion[truth][predicted] += 1;
            }
        }
        let total: usize = confusion.iter().flatten().sum();
        let correct: usize = (0..n).map(|i| confusion[i][i]).sum();
        let per_class = (0..n)
            .map(|i| {
                let support: usize = confusion[i].iter().sum();
                let predicted: usize = confusion.iter().map(|row| row[i]).sum();
                let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
                ClassScore {
                    class: classes[i].clone(),
                    support,
                    precision: ratio(confusion[i][i], predicted),
                    recall: ratio(confusion[i][i], support),
                }
            })
            .collect();
        Self {
            classes: classes.to_vec(),
            confusion,
            accuracy: if total == 0 {
                0.0
            } else {
                correct as f64 / total as f64
            },
            per_class,
            total,
            correct,
        }
    }

    /// A table for the terminal.
    pub fn to_text(&self) -> String {
        let width = self
            .classes
            .iter()
            .map(|c| c.len())
            .max()
            .unwrap_or(5)
            .max(9);
        let mut out = format!(
            "accuracy {:.2} % ({} of {})\n\n{:width$}  precision  recall  clips\n",
            100.0 * self.accuracy,
            self.correct,
            self.total,
            "class"
        );
        for score in &self.per_class {
            out += &format!(
                "{:width$}  {:>8.1} %  {:>5.1} %  {:>5}\n",
                score.class,
                100.0 * score.precision,
                100.0 * score.recall,
                score.support
            );
        }
        out += &format!(
            "\nconfusion (rows: truth, columns: predicted)\n{:width$}",
            ""
        );
        for class in &self.classes {
            out += &format!(" {:>5}", short(class));
        }
        out.push('\n');
        for (class, row) in self.classes.iter().zip(&self.confusion) {
            out += &format!("{class:width$}");
            for count in row {
                out += &format!(" {count:>5}");
            }
            out.push('\n');
        }
        out
    }

    /// Draws the confusion matrix: each cell shaded by its share of the row, with its count.
    pub fn write_png(&self, path: &Path) -> Result<(), TrainError> {
        self.render()
            .save(path)
            .map_err(|e| TrainError::Output(format!("{}: {e}", path.display())))
    }

    pub fn render(&self) -> RgbImage {
        const CELL: u32 = 44;
        const SCALE: u32 = 2;
        let n = self.classes.len() as u32;
        let label_width =
            8 * SCALE * self.classes.iter().map(|c| c.len()).max().unwrap_or(4) as u32 + 16;
        let top = 8 * SCALE * 3 + 16;
        let mut image = RgbImage::from_pixel(
            label_width + n * CELL + 8,
            top + n * CELL + 8,
            Rgb([255, 255, 255]),
        );
        let title = format!("accuracy {:.2} %", 100.0 * self.accuracy);
        draw_text(&mut image, 8, 4, &title, SCALE, Rgb([0, 0, 0]));
        for (i, class) in self.classes.iter().enumerate() {
            let y = top + i as u32 * CELL + (CELL - 8 * SCALE) / 2;
            draw_text(&mut image, 8, y, class, SCALE, Rgb([0, 0, 0]));
            let x = label_width + i as u32 * CELL + 2;
            draw_text(
                &mut image,
                x,
                top - 8 * SCALE - 6,
                &short(class),
                1,
                Rgb([0, 0, 0]),
            );
        }
        for (i, row) in self.confusion.iter().enumerate() {
            let row_total: usize = row.iter().sum::<usize>().max(1);
            for (j, &count) in row.iter().enumerate() {
                let share = count as f64 / row_total as f64;
                let shade = |full: u8| (255.0 - share * (255.0 - full as f64)) as u8;
                let colour = if i == j {
                    Rgb([shade(30), shade(120), shade(60)])
                } else {
                    Rgb([shade(200), shade(40), shade(40)])
                };
                let (x0, y0) = (label_width + j as u32 * CELL, top + i as u32 * CELL);
                for y in y0 + 1..y0 + CELL {
                    for x in x0 + 1..x0 + CELL {
                        image.put_pixel(x, y, colour);
                    }
                }
                let text = count.to_string();
                let ink = if share > 0.55 {
                    Rgb([255, 255, 255])
                } else {
                    Rgb([0, 0, 0])
                };
                let text_x = x0 + (CELL - 8 * text.len() as u32).min(CELL) / 2;
                draw_text(&mut image, text_x, y0 + (CELL - 8) / 2, &text, 1, ink);
            }
        }
        image
    }
}

/// At most five characters of a class name, for column headers.
fn short(class: &str) -> String {
    class.chars().take(5).collect()
}

/// 8×8 bitmap glyphs (font8x8), each pixel drawn `scale`×`scale`.
fn draw_text(image: &mut RgbImage, x: u32, y: u32, text: &str, scale: u32, ink: Rgb<u8>) {
    for (i, ch) in text.chars().enumerate() {
        let Some(glyph) = BASIC_FONTS.get(ch).or_else(|| BASIC_FONTS.get('?')) else {
            continue;
        };
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8u32 {
                if bits & (1 << col) == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        let px = x + (i as u32 * 8 + col) * scale + dx;
                        let py = y + row as u32 * scale + dy;
                        if px < image.width() && py < image.height() {
                            image.put_pixel(px, py, ink);
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scores_follow_the_confusion_matrix() {
        let classes = vec!["a".to_string(), "b".to_string()];
        // truth a: 3 right, 1 called b; truth b: 2 right.
        let pairs = [(0, 0), (0, 0), (0, 0), (0, 1), (1, 1), (1, 1)];
        let eval = Evaluation::from_pairs(&classes, &pairs);
        assert_eq!(eval.confusion, vec![vec![3, 1], vec![0, 2]]);
        assert!((eval.accuracy - 5.0 / 6.0).abs() < 1e-12);
        assert!((eval.per_class[0].recall - 0.75).abs() < 1e-12);
        assert!((eval.per_class[0].precision - 1.0).abs() < 1e-12);
        assert!((eval.per_class[1].precision - 2.0 / 3.0).abs() < 1e-12);
        assert!(eval.to_text().contains("83.33 %"));
        let image = eval.render();
        assert!(image.width() > 88 && image.height() > 88);
    }
}
