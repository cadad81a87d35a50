//! The canvas of SPEC §6: every camera view of a frame composed into one `width × height` RGB
//! image (default 384×320) in a declared layout.
//!
//! Two layouts, chosen per episode from the camera roles it has:
//! - `single`: no wrist view — the head view fills the whole canvas.
//! - `head_wrists`: the head view takes the top `width × head_height` (384×192), the left wrist
//!   the bottom-left half (x 0–191, y 192–319) and the right wrist the bottom-right half
//!   (x 192–383); a missing wrist view leaves its half black (a single wrist view sits in its
//!   own side's half).
//!
//! Each view is fitted to its rectangle by [`Fit`]: `cover` (default) resizes it so that it
//! covers the rectangle with the aspect ratio kept and crops the centre; `letterbox` resizes it
//! to fit inside and centres it on black. The layouts are written into the shard set's index,
//! and the same layout must be used at evaluation.

use serde::{Deserialize, Serialize};
use wamdata_manifests::episode::CameraRole;

/// How a view is fitted into its rectangle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Fit {
    /// Resize to cover the rectangle (aspect kept), crop the centre.
    #[default]
    Cover,
    /// Resize to fit inside the rectangle (aspect kept), centre on black.
    Letterbox,
}

/// The canvas settings (`[canvas]` of `shard.toml`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CanvasConfig {
    /// Canvas width in pixels (384).
    pub width: u32,
    /// Canvas height in pixels (320).
    pub height: u32,
    /// Height of the head view's band in the `head_wrists` layout (192); the wrist views share
    /// the rest.
    pub head_height: u32,
    /// How views are fitted.
    pub fit: Fit,
}

impl Default for CanvasConfig {
    fn default() -> Self {
        CanvasConfig {
            width: 384,
            height: 320,
            head_height: 192,
            fit: Fit::Cover,
        }
    }
}

/// A rectangle of the canvas.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rect {
    /// Left edge.
    pub x: u32,
    /// Top edge.
    pub y: u32,
    /// Width.
    pub w: u32,
    /// Height.
    pub h: u32,
}

/// Where one camera role goes.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewSlot {
    /// The camera role (`head`, `left_wrist`, `right_wrist`).
    pub role: CameraRole,
    /// Its rectangle.
    pub rect: Rect,
}

/// A named layout: the rectangle of every role it places.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Layout {
    /// `single` or `head_wrists`.
    pub name: String,
    /// The views, head first.
    pub views: Vec<ViewSlot>,
}

/// The name of the layout without wrist views.
pub const LAYOUT_SINGLE: &str = "single";
/// The name of the layout with a head band and two wrist halves.
pub const LAYOUT_HEAD_WRISTS: &str = "head_wrists";

impl CanvasConfig {
    /// Checks the sizes; the message names the value.
    pub fn validate(&self) -> Result<(), crate::config::ConfigError> {
        if self.width < 2 || self.height < 2 || self.width > 8192 || self.height > 8192 {
            return Err(crate::config::ConfigError::Value(format!(
                "canvas {}x{} is outside 2..=8192 on a side",
                self.width, self.height
            )));
        }
        if self.head_height == 0 || self.head_height >= self.height {
            return Err(crate::config::ConfigError::Value(format!(
                "canvas.head_height {} must be in 1..{} (the canvas height)",
                self.head_height, self.height
            )));
        }
        Ok(())
    }

    /// Bytes of one RGB canvas.
    pub fn frame_bytes(&self) -> usize {
        self.width as usize * self.height as usize * 3
    }

    /// Both layouts, `single` first.
    pub fn layouts(&self) -> Vec<Layout> {
        let (w, h, hh) = (self.width, self.height, self.head_height);
        let half = w / 2;
        vec![
            Layout {
                name: LAYOUT_SINGLE.into(),
                views: vec![ViewSlot {
                    role: CameraRole::Head,
                    rect: Rect { x: 0, y: 0, w, h },
                }],
            },
            Layout {
                name: LAYOUT_HEAD_WRISTS.into(),
                views: vec![
                    ViewSlot {
                        role: CameraRole::Head,
                        rect: Rect {
                            x: 0,
                            y: 0,
                            w,
                            h: hh,
                        },
                    },
                    ViewSlot {
                        role: CameraRole::LeftWrist,
                        rect: Rect {
                            x: 0,
                            y: hh,
                            w: half,
                            h: h - hh,
                        },
                    },
                    ViewSlot {
                        role: CameraRole::RightWrist,
                        rect: Rect {
                            x: half,
                            y: hh,
                            w: w - half,
                            h: h - hh,
                        },
                    },
                ],
            },
        ]
    }

    /// The layout for an episode with wrist views (`head_wrists`) or without (`single`).
    pub(crate) fn layout_for(&self, has_wrist: bool) -> Layout {
        let mut all = self.layouts();
        if has_wrist {
            all.remove(1)
        } else {
            all.remove(0)
        }
    }
}

/// How a `src_w × src_h` view lands in a rectangle: resize it to `resize`, take the
/// `dst.w × dst.h` region at `crop` of the resized image, and write it at `dst` on the canvas.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Placement {
    /// The size to resize the view to.
    pub resize: (u32, u32),
    /// The top-left corner of the region taken from the resized view.
    pub crop: (u32, u32),
    /// Where that region goes on the canvas.
    pub dst: Rect,
}

/// The placement of a `src_w × src_h` view in `rect` under `fit`.
pub fn place(fit: Fit, src_w: u32, src_h: u32, rect: Rect) -> Placement {
    let (sw, sh) = (f64::from(src_w.max(1)), f64::from(src_h.max(1)));
    let (rw, rh) = (f64::from(rect.w), f64::from(rect.h));
    match fit {
        Fit::Cover => {
            let s = (rw / sw).max(rh / sh);
            let w = ((sw * s).round() as u32).max(rect.w);
            let h = ((sh * s).round() as u32).max(rect.h);
            Placement {
                resize: (w, h),
                crop: ((w - rect.w) / 2, (h - rect.h) / 2),
                dst: rect,
            }
        }
        Fit::Letterbox => {
            let s = (rw / sw).min(rh / sh);
            let w = ((sw * s).round() as u32).clamp(1, rect.w);
            let h = ((sh * s).round() as u32).clamp(1, rect.h);
            Placement {
                resize: (w, h),
                crop: (0, 0),
                dst: Rect {
                    x: rect.x + (rect.w - w) / 2,
                    y: rect.y + (rect.h - h) / 2,
                    w,
                    h,
                },
            }
        }
    }
}

/// Copies the placed region of a resized RGB view (`placement.resize` in size) onto the canvas
/// (`canvas_w` wide, RGB).
pub fn blit(canvas: &mut [u8], canvas_w: u32, view: &[u8], placement: &Placement) {
    let (vw, _) = placement.resize;
    let d = placement.dst;
    let row = d.w as usize * 3;
    for y in 0..d.h as usize {
        let src = ((placement.crop.1 as usize + y) * vw as usize + placement.crop.0 as usize) * 3;
        let dst = ((d.y as usize + y) * canvas_w as usize + d.x as usize) * 3;
        canvas[dst..dst + row].copy_from_slice(&view[src..src + row]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_layouts_follow_spec_section_6() {
        let c = CanvasConfig::default();
        c.validate().unwrap();
        let single = c.layout_for(false);
        assert_eq!(single.name, "single");
        assert_eq!(
            single.views[0].rect,
            Rect {
                x: 0,
                y: 0,
                w: 384,
                h: 320
            }
        );
        let hw = c.layout_for(true);
        let rects: Vec<(CameraRole, Rect)> = hw.views.iter().map(|v| (v.role, v.rect)).collect();
        assert_eq!(
            rects,
            vec![
                (
                    CameraRole::Head,
                    Rect {
                        x: 0,
                        y: 0,
                        w: 384,
                        h: 192
                    }
                ),
                (
                    CameraRole::LeftWrist,
                    Rect {
                        x: 0,
                        y: 192,
                        w: 192,
                        h: 128
                    }
                ),
                (
                    CameraRole::RightWrist,
                    Rect {
                        x: 192,
                        y: 192,
                        w: 192,
                        h: 128
                    }
                ),
            ]
        );
    }

    #[test]
    fn cover_keeps_aspect_and_crops_the_centre() {
        let r = Rect {
            x: 0,
            y: 0,
            w: 384,
            h: 192,
        };
        // 4:3 into 2:1: width-bound, height cropped.
        let p = place(Fit::Cover, 160, 120, r);
        assert_eq!(p.resize, (384, 288));
        assert_eq!(p.crop, (0, 48));
        assert_eq!(p.dst, r);
        // 16:9 into 6:5 (full canvas): height-bound, width cropped.
        let full = Rect {
            x: 0,
            y: 0,
            w: 384,
            h: 320,
        };
        let p = place(Fit::Cover, 192, 108, full);
        assert_eq!(p.resize, (569, 320));
        assert_eq!(p.crop, ((569 - 384) / 2, 0));
    }

    #[test]
    fn letterbox_fits_inside_and_centres() {
        let r = Rect {
            x: 192,
            y: 192,
            w: 192,
            h: 128,
        };
        let p = place(Fit::Letterbox, 96, 72, r);
        assert_eq!(p.resize, (171, 128));
        assert_eq!(p.dst.x, 192 + (192 - 171) / 2);
        assert_eq!(p.dst.y, 192);
    }

    #[test]
    fn blit_copies_the_cropped_region() {
        // A 4x2 view (pixel value = x + 10 y) cropped 1 px on the left into a 2x2 rect at (1, 0)
        // of a 3x2 canvas.
        let view: Vec<u8> = (0..2)
            .flat_map(|y| (0..4).flat_map(move |x| [x + 10 * y; 3]))
            .collect();
        let p = Placement {
            resize: (4, 2),
            crop: (1, 0),
            dst: Rect {
                x: 1,
                y: 0,
                w: 2,
                h: 2,
            },
        };
        let mut canvas = vec![0u8; 3 * 2 * 3];
        blit(&mut canvas, 3, &view, &p);
        let px: Vec<u8> = canvas.chunks(3).map(|c| c[0]).collect();
        assert_eq!(px, vec![0, 1, 2, 0, 11, 12]);
    }
}
