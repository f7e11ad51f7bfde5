//! The HTTP side: the page (embedded in the binary), its JSON API, server-sent events, the grid
//! picture and each tap's clean audio as WAV.

use std::{convert::Infallible, io::Cursor, sync::Arc, time::Duration};

use axum::{
    extract::{Path, State},
    http::{header, StatusCode},
    response::{
        sse::{Event, KeepAlive, Sse},
        Html, IntoResponse, Response,
    },
    routing::get,
    Json, Router,
};
use futures_util::stream::{self, Stream};
use tapmap_runtime::{typed, CancellationToken, RuntimeError, Session};
use tapmap_schemas::{CleanClip, Keys, OccupancyGrid, TapId};
use tokio::sync::broadcast::error::RecvError;

use crate::Hub;

const INDEX_HTML: &str = include_str!("../../../dashboards/operator/index.html");
const APP_JS: &str = include_str!("../../../dashboards/operator/app.js");
const STYLE_CSS: &str = include_str!("../../../dashboards/operator/style.css");

#[derive(Clone)]
pub(crate) struct App {
    pub hub: Arc<Hub>,
    pub session: Session,
    pub keys: Keys,
    /// Where clips are asked for, in order (a site replica first, then the robot's mapper).
    pub clip_sources: Vec<ClipSource>,
    pub shutdown: CancellationToken,
}

#[derive(Clone)]
pub(crate) enum ClipSource {
    Robot,
    Replica(String),
}

pub(crate) fn router(app: App) -> Router {
    Router::new()
        .route("/", get(|| async { Html(INDEX_HTML) }))
        .route(
            "/app.js",
            get(|| async { asset("text/javascript", APP_JS) }),
        )
        .route("/style.css", get(|| async { asset("text/css", STYLE_CSS) }))
        .route("/healthz", get(|| async { "ok" }))
        .route("/api/snapshot", get(snapshot))
        .route("/api/events", get(events))
        .route("/api/grid.png", get(grid_png))
        .route("/api/taps/{tap_id}", get(tap_detail))
        .route("/api/taps/{tap_id}/clean.wav", get(tap_audio))
        .with_state(app)
}

fn asset(content_type: &'static str, body: &'static str) -> Response {
    ([(header::CONTENT_TYPE, content_type)], body).into_response()
}

async fn snapshot(State(app): State<App>) -> Response {
    Json(app.hub.snapshot()).into_response()
}

/// The event stream: a snapshot first, then the changes; a page that fell behind gets a fresh
/// snapshot instead of what it missed. Ends at shutdown so the server can stop.
async fn events(State(app): State<App>) -> Sse<impl Stream<Item = Result<Event, Infallible>>> {
    let (first, receiver) = app.hub.subscribe();
    let hub = Arc::clone(&app.hub);
    let shutdown = app.shutdown.clone();
    let stream = stream::unfold(
        (Some(first), receiver, hub, shutdown),
        |(first, mut receiver, hub, shutdown)| async move {
            if let Some(event) = first {
                return Some((to_sse(event), (None, receiver, hub, shutdown)));
            }
            let event = tokio::select! {
                _ = shutdown.cancelled() => return None,
                received = receiver.recv() => match received {
                    Ok(event) => event,
                    Err(RecvError::Lagged(_)) => hub.snapshot_event(),
                    Err(RecvError::Closed) => return None,
                },
            };
            Some((to_sse(event), (None, receiver, hub, shutdown)))
        },
    );
    Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(10)))
}

fn to_sse(event: crate::state::PageEvent) -> Result<Event, Infallible> {
    Ok(Event::default().event(event.name).data(event.data))
}

async fn grid_png(State(app): State<App>) -> Response {
    match app.hub.grid_png() {
        Some(png) => (
            [
                (header::CONTENT_TYPE, "image/png"),
                (header::CACHE_CONTROL, "no-store"),
            ],
            png,
        )
            .into_response(),
        None => (StatusCode::NOT_FOUND, "no occupancy grid yet").into_response(),
    }
}

async fn tap_detail(State(app): State<App>, Path(tap_id): Path<String>) -> Response {
    match app.hub.tap(&tap_id) {
        Some(detail) => Json(detail).into_response(),
        None => (StatusCode::NOT_FOUND, format!("no tap {tap_id} on the map")).into_response(),
    }
}

async fn tap_audio(State(app): State<App>, Path(tap_id): Path<String>) -> Response {
    let tap_id = match TapId::new(&tap_id) {
        Ok(tap_id) => tap_id,
        Err(err) => return (StatusCode::BAD_REQUEST, err.to_string()).into_response(),
    };
    let mut last_error = String::from("no clip source");
    for source in &app.clip_sources {
        let key = match source {
            ClipSource::Robot => Ok(app.keys.audio_clean(&tap_id)),
            ClipSource::Replica(site) => app.keys.replica_audio_clean(site, &tap_id),
        };
        let key = match key {
            Ok(key) => key,
            Err(err) => return (StatusCode::BAD_REQUEST, err.to_string()).into_response(),
        };
        match typed::get::<CleanClip>(&app.session, &key, Duration::from_secs(3)).await {
            Ok(clip) => {
                return match wav(&clip) {
                    Ok(bytes) => ([(header::CONTENT_TYPE, "audio/wav")], bytes).into_response(),
                    Err(err) => (StatusCode::INTERNAL_SERVER_ERROR, err).into_response(),
                }
            }
            Err(err) => last_error = err.to_string(),
        }
    }
    // A refusal means no source holds the clip; anything else, that none answered.
    let status = if last_error.contains("refused") {
        StatusCode::NOT_FOUND
    } else {
        StatusCode::BAD_GATEWAY
    };
    (status, last_error).into_response()
}

/// A clean clip as 16-bit mono WAV (what every browser plays).
fn wav(clip: &CleanClip) -> Result<Vec<u8>, String> {
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: clip.sample_rate_hz,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut bytes = Cursor::new(Vec::new());
    let mut writer = hound::WavWriter::new(&mut bytes, spec).map_err(|e| e.to_string())?;
    for sample in clip.samples.to_f32() {
        let value = (sample.clamp(-1.0, 1.0) * f32::from(i16::MAX)) as i16;
        writer.write_sample(value).map_err(|e| e.to_string())?;
    }
    writer.finalize().map_err(|e| e.to_string())?;
    Ok(bytes.into_inner())
}

/// The grid as map_server draws it: free white, occupied black, unknown grey, north up.
pub(crate) fn encode_grid_png(grid: &OccupancyGrid) -> Result<Vec<u8>, png::EncodingError> {
    let (width, height) = (grid.width as usize, grid.height as usize);
    let cells: Vec<i8> = grid.cells_i8().collect();
    let mut pixels = vec![0u8; width * height];
    for row in 0..height {
        // Image row 0 is the top, the grid's last row (largest y).
        let source = &cells[(height - 1 - row) * width..(height - row) * width];
        let target = &mut pixels[row * width..(row + 1) * width];
        for (pixel, cell) in target.iter_mut().zip(source) {
            *pixel = match *cell {
                value if value < 0 => 205,
                value => (254 - i32::from(value.min(100)) * 254 / 100) as u8,
            };
        }
    }
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, grid.width, grid.height);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_compression(png::Compression::Fast);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(&pixels)?;
    writer.finish()?;
    Ok(out)
}

/// The latest grid from whoever serves it (used once at start; then the live stream).
pub(crate) async fn fetch_grid(
    session: &Session,
    key: &str,
) -> Result<OccupancyGrid, RuntimeError> {
    typed::get(session, key, Duration::from_secs(5)).await
}

#[cfg(test)]
mod tests {
    use tapmap_schemas::Pose2D;

    use super::*;

    #[test]
    fn the_grid_picture_is_north_up_in_map_server_shades() {
        // 2 × 2: row 0 (bottom) free, occupied; row 1 (top) unknown, half.
        let grid = OccupancyGrid::new(
            0,
            0.05,
            2,
            2,
            Pose2D::new(0.0, 0.0, 0.0),
            vec![0, 100, -1, 50],
        )
        .unwrap();
        let png = encode_grid_png(&grid).unwrap();
        let decoder = png::Decoder::new(Cursor::new(png));
        let mut reader = decoder.read_info().unwrap();
        let mut pixels = vec![0; reader.output_buffer_size().unwrap()];
        reader.next_frame(&mut pixels).unwrap();
        assert_eq!(&pixels[..4], &[205, 127, 254, 0]);
    }
}
