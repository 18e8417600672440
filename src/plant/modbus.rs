//! The Modbus TCP server for the cell's PLC (`tokio-modbus`): input
//! registers 0–17 from the latest station status, holding registers
//! 100–103 (scheme, acknowledge alarms, job number) writable only when
//! allowed. Each connection is its own task reading a shared status, so a
//! slow client stalls only itself and the engine never waits. The map is in
//! `docs/protocols/modbus.md`.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, AtomicUsize, Ordering};

use crossbeam_channel::Sender;
use tokio::sync::watch;
use tokio_modbus::prelude::{ExceptionCode, Request, Response};
use tokio_modbus::server::Service;
use tokio_modbus::server::tcp::Server;

use super::view::{
    HOLDING_FIRST, HOLDING_REGISTERS, INPUT_REGISTERS, StationStatus, get_u32, put_u32,
    scheme_code, scheme_from_code,
};
use crate::engine::Command;

/// Connections served at once; more are closed at once.
pub const MAX_CLIENTS: usize = 16;
/// The most registers one request may read (Modbus: 125).
const MAX_READ: u16 = 125;

/// What every connection shares.
pub(super) struct PlcShared {
    /// The newest station status.
    pub status: watch::Receiver<Arc<StationStatus>>,
    /// Holding-register writes are allowed.
    pub write: bool,
    /// The job number (holding registers 102–103).
    pub job: Arc<AtomicU32>,
    /// Commands to the engine.
    pub commands: Sender<Command>,
    /// Connections open now.
    pub clients: AtomicUsize,
}

/// One connection's service; it counts itself out when the connection ends.
struct PlcService {
    shared: Arc<PlcShared>,
}

impl Drop for PlcService {
    fn drop(&mut self) {
        self.shared.clients.fetch_sub(1, Ordering::Relaxed);
    }
}

impl Service for PlcService {
    type Request = Request<'static>;
    type Response = Response;
    type Exception = ExceptionCode;
    type Future = std::future::Ready<Result<Response, ExceptionCode>>;

    fn call(&self, req: Self::Request) -> Self::Future {
        std::future::ready(answer(&self.shared, req))
    }
}

/// A range `[addr, addr + n)` inside `[first, first + count)`, as offsets.
fn span(
    addr: u16,
    n: usize,
    first: u16,
    count: u16,
) -> Result<std::ops::Range<usize>, ExceptionCode> {
    let start = usize::from(addr)
        .checked_sub(usize::from(first))
        .ok_or(ExceptionCode::IllegalDataAddress)?;
    let end = start + n;
    if end > usize::from(count) {
        return Err(ExceptionCode::IllegalDataAddress);
    }
    Ok(start..end)
}

fn read_quantity(n: u16) -> Result<usize, ExceptionCode> {
    if n == 0 || n > MAX_READ {
        return Err(ExceptionCode::IllegalDataValue);
    }
    Ok(usize::from(n))
}

/// The holding registers now: scheme, 0, job (high word first).
fn holding(shared: &PlcShared) -> [u16; HOLDING_REGISTERS as usize] {
    let scheme = shared.status.borrow().scheme.map_or(u16::MAX, scheme_code);
    let mut h = [scheme, 0, 0, 0];
    put_u32(&mut h[2..4], shared.job.load(Ordering::Relaxed));
    h
}

/// One request's answer (Modbus exception codes: 01 function or write not
/// allowed, 02 address, 03 value).
fn answer(shared: &PlcShared, req: Request<'static>) -> Result<Response, ExceptionCode> {
    match req {
        Request::ReadInputRegisters(addr, n) => {
            let n = read_quantity(n)?;
            let r = span(addr, n, 0, INPUT_REGISTERS)?;
            let regs = shared.status.borrow().input_registers();
            Ok(Response::ReadInputRegisters(regs[r].to_vec()))
        }
        Request::ReadHoldingRegisters(addr, n) => {
            let n = read_quantity(n)?;
            let r = span(addr, n, HOLDING_FIRST, HOLDING_REGISTERS)?;
            Ok(Response::ReadHoldingRegisters(holding(shared)[r].to_vec()))
        }
        Request::WriteSingleRegister(addr, value) => {
            write(shared, addr, &[value])?;
            Ok(Response::WriteSingleRegister(addr, value))
        }
        Request::WriteMultipleRegisters(addr, values) => {
            if values.is_empty() || values.len() > 123 {
                return Err(ExceptionCode::IllegalDataValue);
            }
            write(shared, addr, &values)?;
            Ok(Response::WriteMultipleRegisters(addr, values.len() as u16))
        }
        _ => Err(ExceptionCode::IllegalFunction),
    }
}

/// Applies a write to holding registers 100–103: all of it or nothing.
fn write(shared: &PlcShared, addr: u16, values: &[u16]) -> Result<(), ExceptionCode> {
    if !shared.write {
        return Err(ExceptionCode::IllegalFunction);
    }
    let r = span(addr, values.len(), HOLDING_FIRST, HOLDING_REGISTERS)?;
    let mut regs = holding(shared);
    let mut scheme = None;
    let mut acknowledge = false;
    for (offset, &v) in r.clone().zip(values) {
        match offset {
            0 => scheme = Some(scheme_from_code(v).ok_or(ExceptionCode::IllegalDataValue)?),
            1 => match v {
                0 => {}
                1 => acknowledge = true,
                _ => return Err(ExceptionCode::IllegalDataValue),
            },
            _ => {}
        }
        regs[offset] = v;
    }
    if let Some(s) = scheme
        && shared.commands.send(Command::SelectScheme(s)).is_err()
    {
        tracing::warn!("Modbus: the engine has stopped; the scheme selection is dropped");
    }
    if acknowledge && shared.commands.send(Command::AcknowledgeAlarms).is_err() {
        tracing::warn!("Modbus: the engine has stopped; the acknowledgement is dropped");
    }
    if r.end > 2 {
        shared.job.store(get_u32(&regs[2..4]), Ordering::Relaxed);
    }
    Ok(())
}

/// Serves Modbus TCP on a bound listener until the runtime stops.
pub(super) async fn serve(listener: std::net::TcpListener, shared: Arc<PlcShared>) {
    let addr = listener.local_addr().ok();
    let listener = match listener
        .set_nonblocking(true)
        .and_then(|()| tokio::net::TcpListener::from_std(listener))
    {
        Ok(l) => l,
        Err(e) => {
            tracing::error!(
                "Modbus server on {addr:?} cannot start: {e}",
                e = crate::util::Chain(&e)
            );
            return;
        }
    };
    let server = Server::new(listener);
    let on_connected = |stream: tokio::net::TcpStream, peer: SocketAddr| {
        let shared = shared.clone();
        async move {
            if shared.clients.fetch_add(1, Ordering::Relaxed) >= MAX_CLIENTS {
                shared.clients.fetch_sub(1, Ordering::Relaxed);
                tracing::warn!("Modbus: {peer} refused ({MAX_CLIENTS} clients already)");
                return Ok(None);
            }
            if let Err(e) = stream.set_nodelay(true) {
                tracing::debug!(
                    "Modbus: {peer}: cannot set TCP_NODELAY: {e}",
                    e = crate::util::Chain(&e)
                );
            }
            Ok(Some((PlcService { shared }, stream)))
        }
    };
    loop {
        // A malformed frame ends only its own connection (the codec's
        // error); an accept error (out of file handles) is waited out.
        let outcome = server
            .serve(&on_connected, |e| {
                tracing::debug!(
                    "Modbus: a connection closed: {e}",
                    e = crate::util::Chain(&e)
                );
            })
            .await;
        if let Err(e) = outcome {
            tracing::warn!(
                "Modbus server: {e}; accepting again in 1 s",
                e = crate::util::Chain(&e)
            );
            tokio::time::sleep(std::time::Duration::from_secs(1)).await;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinds::Scheme;
    use crate::plant::view::fixture_snapshot;

    fn shared(write: bool) -> (Arc<PlcShared>, crossbeam_channel::Receiver<Command>) {
        let st = StationStatus::from_snapshot(&fixture_snapshot(), true, "s1", 0);
        let (_tx, rx) = watch::channel(Arc::new(st));
        let (ctx, crx) = crossbeam_channel::unbounded();
        let s = PlcShared {
            status: rx,
            write,
            job: Arc::new(AtomicU32::new(0)),
            commands: ctx,
            clients: AtomicUsize::new(0),
        };
        (Arc::new(s), crx)
    }

    #[test]
    fn reads_and_exceptions() {
        let (s, _) = shared(false);
        let Ok(Response::ReadInputRegisters(r)) = answer(&s, Request::ReadInputRegisters(0, 18))
        else {
            panic!("read refused")
        };
        assert_eq!(r.len(), 18);
        let Ok(Response::ReadInputRegisters(r)) = answer(&s, Request::ReadInputRegisters(14, 1))
        else {
            panic!("read refused")
        };
        assert_eq!(r, vec![50]);
        use ExceptionCode::{IllegalDataAddress, IllegalDataValue, IllegalFunction};
        for (req, code) in [
            (Request::ReadInputRegisters(9999, 1), IllegalDataAddress),
            (Request::ReadInputRegisters(17, 2), IllegalDataAddress),
            (Request::ReadHoldingRegisters(99, 1), IllegalDataAddress),
            (Request::ReadInputRegisters(0, 0), IllegalDataValue),
            (Request::WriteSingleRegister(100, 1), IllegalFunction),
            (Request::WriteSingleRegister(9999, 1), IllegalFunction),
            (Request::ReadCoils(0, 1), IllegalFunction),
        ] {
            assert_eq!(answer(&s, req.clone()).unwrap_err(), code, "{req:?}");
        }
        let Ok(Response::ReadHoldingRegisters(h)) =
            answer(&s, Request::ReadHoldingRegisters(100, 4))
        else {
            panic!("read refused")
        };
        assert_eq!(h, vec![2, 0, 0, 0], "YLGS, no job");
    }

    #[test]
    fn writes_when_allowed_are_all_or_nothing() {
        let (s, commands) = shared(true);
        let ok = |req| answer(&s, req).unwrap();
        ok(Request::WriteSingleRegister(100, 3));
        assert_eq!(
            commands.try_recv().unwrap(),
            Command::SelectScheme(Scheme::Fused)
        );
        ok(Request::WriteSingleRegister(101, 1));
        assert_eq!(commands.try_recv().unwrap(), Command::AcknowledgeAlarms);
        ok(Request::WriteMultipleRegisters(
            102,
            vec![0x0001, 0x0002].into(),
        ));
        assert_eq!(s.job.load(Ordering::Relaxed), 0x0001_0002);
        ok(Request::WriteSingleRegister(103, 7));
        assert_eq!(s.job.load(Ordering::Relaxed), 0x0001_0007);
        let e = |req| answer(&s, req).unwrap_err();
        assert_eq!(
            e(Request::WriteMultipleRegisters(
                100,
                vec![9, 0, 5, 5].into()
            )),
            ExceptionCode::IllegalDataValue
        );
        assert_eq!(
            s.job.load(Ordering::Relaxed),
            0x0001_0007,
            "nothing applied"
        );
        assert_eq!(
            e(Request::WriteSingleRegister(101, 2)),
            ExceptionCode::IllegalDataValue
        );
        assert_eq!(
            e(Request::WriteSingleRegister(104, 1)),
            ExceptionCode::IllegalDataAddress
        );
        assert_eq!(
            e(Request::WriteMultipleRegisters(103, vec![1, 2].into())),
            ExceptionCode::IllegalDataAddress
        );
        assert!(commands.try_recv().is_err());
    }
}
