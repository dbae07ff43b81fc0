//! The accepted sockets, wrapped so that hyper's own error responses carry the documented body.
//!
//! When a request cannot even be parsed (a URI over hyper's limit, a header block over its
//! buffer, a malformed request line) hyper answers by itself, before any handler runs, with a
//! bare head: `HTTP/1.1 414 URI Too Long`, `content-length: 0`, no content type. Every other
//! error of the service is `{"error": {"code", "message"}}` JSON, and clients (and the OpenAPI
//! document) rely on that. There is no hook for these responses in hyper, so [`ErrorBodies`]
//! rewrites exactly those heads on their way out: status 400, 414 or 431, a zero content
//! length and no content type, which no handler of this service ever sends (they all answer
//! JSON with a body).

use std::io;
use std::pin::Pin;
use std::task::{Context, Poll};

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};

/// A listener whose connections are [`ErrorBodies`] streams.
pub struct Listener(pub TcpListener);

impl axum::serve::Listener for Listener {
    type Io = ErrorBodies<TcpStream>;
    type Addr = std::net::SocketAddr;

    async fn accept(&mut self) -> (Self::Io, Self::Addr) {
        let (io, addr) = axum::serve::Listener::accept(&mut self.0).await;
        (ErrorBodies::new(io), addr)
    }

    fn local_addr(&self) -> io::Result<Self::Addr> {
        self.0.local_addr()
    }
}

/// A stream that rewrites hyper's bodiless 400 / 414 / 431 heads into responses with the
/// service's JSON error body (and `connection: close`: hyper closes such a connection anyway).
pub struct ErrorBodies<S> {
    inner: S,
    /// A rewritten response still to be written, and how much of it has been.
    pending: Vec<u8>,
    written: usize,
}

impl<S> ErrorBodies<S> {
    pub fn new(inner: S) -> Self {
        Self {
            inner,
            pending: Vec::new(),
            written: 0,
        }
    }
}

/// `(code, message)` of the statuses hyper answers by itself.
fn error_for(status: &[u8]) -> Option<(&'static str, &'static str)> {
    match status {
        b"400" => Some((
            "bad_request",
            "the request could not be parsed as HTTP/1.1 (request line or headers malformed)",
        )),
        b"414" => Some((
            "uri_too_long",
            "the request URI is longer than the server accepts",
        )),
        b"431" => Some((
            "headers_too_large",
            "the request's header block is larger than the server accepts",
        )),
        _ => None,
    }
}

/// The replacement of `buf` when it begins with one of hyper's automatic error heads.
pub fn rewrite(buf: &[u8]) -> Option<Vec<u8>> {
    let rest = buf.strip_prefix(b"HTTP/1.1 ")?;
    let (code, message) = error_for(rest.get(..3)?)?;
    let end = buf.windows(4).position(|w| w == b"\r\n\r\n")? + 4;
    let head = std::str::from_utf8(&buf[..end]).ok()?;
    let mut lines = head.split("\r\n");
    let status_line = lines.next()?;
    let mut zero_length = false;
    let mut kept = Vec::new();
    for line in lines.filter(|l| !l.is_empty()) {
        let name = line
            .split(':')
            .next()
            .unwrap_or("")
            .trim()
            .to_ascii_lowercase();
        match name.as_str() {
            "content-type" => return None, // a handler's response, not hyper's own
            "content-length" => {
                if line.split(':').nth(1).map(str::trim) != Some("0") {
                    return None;
                }
                zero_length = true;
            }
            "connection" => {}
            _ => kept.push(line),
        }
    }
    if !zero_length {
        return None;
    }
    let body = serde_json::json!({"error": {"code": code, "message": message}}).to_string();
    let mut out = format!(
        "{status_line}\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n",
        body.len()
    );
    for l in kept {
        out.push_str(l);
        out.push_str("\r\n");
    }
    out.push_str("\r\n");
    out.push_str(&body);
    let mut out = out.into_bytes();
    out.extend_from_slice(&buf[end..]);
    Some(out)
}

impl<S: AsyncWrite + Unpin> ErrorBodies<S> {
    /// Write what is pending; Ready(Ok) once nothing is.
    fn poll_pending(&mut self, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        while self.written < self.pending.len() {
            let n = match Pin::new(&mut self.inner).poll_write(cx, &self.pending[self.written..]) {
                Poll::Ready(Ok(n)) => n,
                Poll::Ready(Err(e)) => return Poll::Ready(Err(e)),
                Poll::Pending => return Poll::Pending,
            };
            if n == 0 {
                return Poll::Ready(Err(io::ErrorKind::WriteZero.into()));
            }
            self.written += n;
        }
        self.pending.clear();
        self.written = 0;
        Poll::Ready(Ok(()))
    }
}

impl<S: AsyncRead + Unpin> AsyncRead for ErrorBodies<S> {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_read(cx, buf)
    }
}

impl<S: AsyncWrite + Unpin> AsyncWrite for ErrorBodies<S> {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        match this.poll_pending(cx) {
            Poll::Ready(Ok(())) => {}
            Poll::Ready(Err(e)) => return Poll::Ready(Err(e)),
            Poll::Pending => return Poll::Pending,
        }
        if let Some(out) = rewrite(buf) {
            tracing::debug!("hyper's bodiless error head rewritten with a JSON error body");
            this.pending = out;
            this.written = 0;
            // The caller's bytes are taken; the replacement goes out now or at the next poll.
            if let Poll::Ready(Err(e)) = this.poll_pending(cx) {
                return Poll::Ready(Err(e));
            }
            return Poll::Ready(Ok(buf.len()));
        }
        Pin::new(&mut this.inner).poll_write(cx, buf)
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        match this.poll_pending(cx) {
            Poll::Ready(Ok(())) => Pin::new(&mut this.inner).poll_flush(cx),
            other => other,
        }
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        match this.poll_pending(cx) {
            Poll::Ready(Ok(())) => Pin::new(&mut this.inner).poll_shutdown(cx),
            other => other,
        }
    }

    /// Not vectored: hyper then writes each response head as one flat buffer, which is what
    /// [`rewrite`] inspects.
    fn is_write_vectored(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hypers_own_heads_get_the_json_body() {
        let head = b"HTTP/1.1 414 URI Too Long\r\ncontent-length: 0\r\ndate: Thu, 24 Dec 2026 19:00:00 GMT\r\n\r\n";
        let out = String::from_utf8(rewrite(head).unwrap()).unwrap();
        let (h, body) = out.split_once("\r\n\r\n").unwrap();
        assert!(h.starts_with("HTTP/1.1 414 URI Too Long\r\n"), "{h}");
        assert!(h.contains("content-type: application/json"));
        assert!(h.contains(&format!("content-length: {}", body.len())));
        assert!(h.contains("date: Thu, 24 Dec 2026"));
        let v: serde_json::Value = serde_json::from_str(body).unwrap();
        assert_eq!(v["error"]["code"], "uri_too_long");
        for (status, code) in [
            ("400 Bad Request", "bad_request"),
            ("431 Request Header Fields Too Large", "headers_too_large"),
        ] {
            let head = format!("HTTP/1.1 {status}\r\ncontent-length: 0\r\n\r\n");
            let out = String::from_utf8(rewrite(head.as_bytes()).unwrap()).unwrap();
            assert!(out.contains(code), "{out}");
        }
    }

    #[test]
    fn handler_responses_pass_unchanged() {
        for head in [
            // a handler's 400 with the JSON body
            &b"HTTP/1.1 400 Bad Request\r\ncontent-type: application/json\r\ncontent-length: 52\r\n\r\n{}"[..],
            &b"HTTP/1.1 200 OK\r\ncontent-length: 0\r\n\r\n"[..],
            &b"HTTP/1.1 404 Not Found\r\ncontent-length: 0\r\n\r\n"[..],
            &b"HTTP/1.1 400 Bad Request\r\ncontent-length: 7\r\n\r\nabcdefg"[..],
            &b"HTTP/1.1 414 URI Too Long\r\ncontent-length: 0\r\n"[..], // head incomplete
            &b"{\"error\": 1}"[..],
        ] {
            assert!(rewrite(head).is_none(), "{}", String::from_utf8_lossy(head));
        }
    }
}
