//! Async tokio clients: RTDE (a handshake session and a streaming, reconnecting client), the
//! primary-interface program sender, and the dashboard client.

mod dashboard_client;
mod primary_client;
mod rtde_client;
mod rtde_session;

pub use dashboard_client::{read_line_bounded, DashboardClient, MAX_LINE};
pub use primary_client::{PrimaryClient, ProgramReport, WaitFor};
pub use rtde_client::{LinkState, RtdeClient, RtdeConfig, Sample, SampleTap, SessionInfo};
pub use rtde_session::{
    ClientState, EachSample, InputRecipe, NotFoundPolicy, OutputRecipe, RtdeSession,
    DEFAULT_READ_TIMEOUT, MAX_REQUEST_RETRIES,
};
