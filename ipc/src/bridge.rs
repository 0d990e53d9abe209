//! The tokio bridge: iceoryx2 has no async API, so hpd's [`StepClient`] lives on a thread of
//! its own and tokio talks to it through channels.
//!
//! Dropping the future returned by [`AsyncStepClient::step`] abandons the request: the
//! bridge thread sees the closed reply channel within [`crate::step::POLL_SLICE`], drops the
//! iceoryx2 request, and the learner cancels its computation.

use std::sync::mpsc;
use std::time::Duration;

use tokio::sync::oneshot;

use crate::{Domain, IpcError, PeerWatch, Role, StepClient, StepRequest, StepResponse, Wait};

struct Command {
    request: StepRequest,
    timeout: Duration,
    reply: oneshot::Sender<Result<StepResponse, IpcError>>,
}

/// An async handle to a [`StepClient`] on its own thread. Cheap to clone.
#[derive(Debug, Clone)]
pub struct AsyncStepClient {
    commands: mpsc::Sender<Command>,
    learner: PeerWatch,
}

impl AsyncStepClient {
    /// Starts the bridge thread and opens the services of `domain` on it.
    pub fn spawn(domain: &Domain) -> Result<Self, IpcError> {
        Self::spawn_with_wait(domain, Wait::Events)
    }

    /// [`AsyncStepClient::spawn`], the client waiting for responses the way `wait` says.
    pub fn spawn_with_wait(domain: &Domain, wait: Wait) -> Result<Self, IpcError> {
        let (commands, rx) = mpsc::channel::<Command>();
        let (ready_tx, ready_rx) = mpsc::channel::<Result<(), IpcError>>();
        let thread_domain = domain.clone();
        std::thread::Builder::new()
            .name("ipc-step-client".into())
            .spawn(move || {
                let mut client = match StepClient::new(&thread_domain) {
                    Ok(c) => {
                        let c = c.with_wait(wait);
                        let _ = ready_tx.send(Ok(()));
                        c
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                // Ends when every AsyncStepClient is dropped.
                while let Ok(cmd) = rx.recv() {
                    if cmd.reply.is_closed() {
                        continue;
                    }
                    let result = client.step(&cmd.request, cmd.timeout, || cmd.reply.is_closed());
                    let _ = cmd.reply.send(result);
                }
            })
            .map_err(|e| IpcError::iox("spawn the step client thread", e))?;
        ready_rx.recv().map_err(|_| IpcError::BridgeClosed)??;
        Ok(AsyncStepClient {
            commands,
            learner: PeerWatch::new(domain, Role::Learner),
        })
    }

    /// The learner's liveness watch (file-based, usable from any thread).
    pub fn learner(&self) -> &PeerWatch {
        &self.learner
    }

    /// Sends `request` and waits for the learner's answer (see [`StepClient::step`]).
    pub async fn step(
        &self,
        request: StepRequest,
        timeout: Duration,
    ) -> Result<StepResponse, IpcError> {
        let (reply, rx) = oneshot::channel();
        self.commands
            .send(Command {
                request,
                timeout,
                reply,
            })
            .map_err(|_| IpcError::BridgeClosed)?;
        rx.await.map_err(|_| IpcError::BridgeClosed)?
    }
}
