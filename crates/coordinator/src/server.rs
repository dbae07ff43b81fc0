//! Starting the service: open and migrate the database, start the writer, bind, serve.

use std::future::Future;
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;

use crate::artifacts::ArtifactStore;
use crate::auth::Auth;
use crate::db::{self, Durability};
use crate::error::StartError;
use crate::http::{AppState, router};
use crate::metrics::Metrics;
use crate::read::Reader;
use crate::writer::Writer;

#[derive(Debug, Clone)]
pub struct ServeOptions {
    pub db: PathBuf,
    pub bind: String,
    pub auth: Auth,
    /// Largest JSON body (bytes).
    pub max_body: usize,
    /// Largest artifact upload (bytes).
    pub max_artifact: usize,
    pub durability: Durability,
}

/// Run until `shutdown` resolves. Prints `listening on http://ADDR` on stdout once bound (tests
/// and scripts that bind port 0 read the port from it).
pub async fn serve(
    opts: ServeOptions,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), StartError> {
    if let Some(dir) = opts.db.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir)?;
        }
    }
    let (conn, pool) = db::open(&opts.db, opts.durability).await?;
    let metrics = Arc::new(Metrics::default());
    let artifacts = ArtifactStore::beside(&opts.db, opts.max_artifact)?;
    let writer = Writer::start(conn, metrics.clone(), Some(artifacts.root().to_path_buf())).await?;
    let state = AppState {
        writer,
        reader: Reader::new(pool),
        auth: Arc::new(opts.auth.clone()),
        metrics,
        artifacts: Arc::new(artifacts),
    };
    let app = router(state, opts.max_body);
    let listener = tokio::net::TcpListener::bind(&opts.bind).await?;
    let addr = listener.local_addr()?;
    tracing::info!(%addr, db = %opts.db.display(), "coordinator listening");
    println!("listening on http://{addr}");
    let _ = std::io::stdout().flush();
    // Every accepted socket goes through conn::ErrorBodies: hyper's own 400/414/431 answers
    // get the documented JSON error body too.
    axum::serve(crate::conn::Listener(listener), app)
        .with_graceful_shutdown(shutdown)
        .await?;
    tracing::info!("coordinator stopped");
    Ok(())
}
