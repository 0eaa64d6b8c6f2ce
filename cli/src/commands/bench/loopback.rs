//! A router on a free loopback port, for the benchmarks that measure traffic through zenoh.

use std::time::Instant;

use anyhow::bail;

/// A free loopback port and its zenoh endpoint, for a router a benchmark starts.
pub fn loopback_endpoint() -> anyhow::Result<(u16, String)> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    Ok((port, format!("tcp/127.0.0.1:{port}")))
}

/// Waits up to 20 s for a router to listen on the loopback `port`.
pub fn wait_for_router(port: u16) -> anyhow::Result<()> {
    let deadline = Instant::now() + std::time::Duration::from_secs(20);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        if Instant::now() > deadline {
            bail!("the router did not listen on tcp/127.0.0.1:{port} within 20 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    Ok(())
}
