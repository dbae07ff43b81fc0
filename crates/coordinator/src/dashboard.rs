//! The dashboard: one static page (HTML, CSS and one JS file, embedded in the binary) served at
//! `/` and `/dashboard`. It has no data of its own: the script reads the coordinator's JSON API
//! from the same origin (studies, trials, leaderboard, posterior, metrics artifacts) and draws
//! the plots as inline SVG. No CDN, no other network. Reads that need a token get it from a
//! field of the page (kept in localStorage) or `?token=`, sent as `Authorization: Bearer`.

use axum::http::header;
use axum::response::IntoResponse;

const INDEX_HTML: &str = include_str!("dashboard/index.html");
const APP_JS: &str = include_str!("dashboard/app.js");
const STYLE_CSS: &str = include_str!("dashboard/style.css");

/// Headers of every dashboard file: revalidate on each load (a new binary serves a new page),
/// never framed by another site, no content sniffing.
fn asset(content_type: &'static str, body: &'static str) -> impl IntoResponse {
    (
        [
            (header::CONTENT_TYPE, content_type),
            (header::CACHE_CONTROL, "no-cache"),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
            (header::X_FRAME_OPTIONS, "DENY"),
            (header::REFERRER_POLICY, "no-referrer"),
        ],
        body,
    )
}

pub async fn page() -> impl IntoResponse {
    asset("text/html; charset=utf-8", INDEX_HTML)
}

pub async fn script() -> impl IntoResponse {
    asset("text/javascript; charset=utf-8", APP_JS)
}

pub async fn style() -> impl IntoResponse {
    asset("text/css; charset=utf-8", STYLE_CSS)
}

#[cfg(test)]
mod tests {
    #[test]
    fn page_loads_only_its_own_files() {
        let html = super::INDEX_HTML;
        assert!(html.contains("/dashboard/app.js") && html.contains("/dashboard/style.css"));
        for f in [super::INDEX_HTML, super::APP_JS, super::STYLE_CSS] {
            // The SVG namespace is a name, not a fetch.
            let f = f.replace("http://www.w3.org/2000/svg", "");
            assert!(
                !f.contains("http://") && !f.contains("https://") && !f.contains("//cdn"),
                "the dashboard must not load anything from another origin"
            );
        }
    }
}
