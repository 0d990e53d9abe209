//! One RTDE connection and its handshake as small named steps over [`ClientState`]
//! (URCL `RTDEClient::setupCommunication`): negotiate the protocol version (2, falling back to
//! 1), get the controller version, set up outputs (frequency capped by the controller), set up
//! inputs, start, pause, stream, send inputs. Text messages are accepted at any step.
//!
//! Every error leaving a step carries host, port and the step's name.

use std::collections::VecDeque;
use std::time::Duration;

use tokio::io::AsyncWriteExt;
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};

use crate::connection::{connect_tcp, with_timeout, PackageReader};
use crate::error::{Error, Result};
use crate::rtde::{
    self, encode_data, split_data, ClientPackage, ControllerPackage, FieldStatus,
    GetUrControlVersion, PackageType, Pause, ProtocolVersion, Recipe, RequestProtocolVersion,
    SetupInputs, SetupOutputs, Start, TextMessage, UrControlVersion, Value, HEADER_SIZE,
    MAX_NAME_LIST_BYTES,
};

/// URCL `MAX_REQUEST_RETRIES`: other packages tolerated while waiting for a reply.
pub const MAX_REQUEST_RETRIES: usize = 5;
/// ur_rtde's read timeout: no data for this long is an error.
pub const DEFAULT_READ_TIMEOUT: Duration = Duration::from_millis(2500);
/// Text messages kept for [`RtdeSession::messages`].
const MAX_KEPT_MESSAGES: usize = 64;

/// Where the handshake stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClientState {
    /// TCP connected, nothing negotiated.
    Connected,
    /// Protocol version agreed.
    Negotiated,
    /// Output recipe set up (inputs may follow).
    Configured,
    /// Outputs streaming.
    Running,
    /// Streaming paused (inputs may still be set up and sent).
    Paused,
}

/// What to do when the controller answers `NOT_FOUND` for output fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NotFoundPolicy {
    /// Fail with the names (the default).
    #[default]
    Fail,
    /// Set up again without them (URCL `ignore_unavailable_outputs`); they are reported in
    /// [`OutputRecipe::dropped`].
    Drop,
}

/// What [`RtdeSession::next_data_each`] lends every package it skips to.
pub type EachSample<'a> = &'a mut (dyn FnMut(&[Value]) + Send);

/// An output recipe the controller accepted.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputRecipe {
    /// Recipe id (v2).
    pub id: Option<u8>,
    /// Fields with the controller's types.
    pub recipe: Recipe,
    /// Output frequency (Hz).
    pub frequency: f64,
    /// Names dropped because the controller does not know them.
    pub dropped: Vec<String>,
}

/// An input recipe the controller accepted.
#[derive(Debug, Clone, PartialEq)]
pub struct InputRecipe {
    /// Recipe id (1, 2, ... per connection).
    pub id: u8,
    /// Fields with the controller's types.
    pub recipe: Recipe,
}

/// One RTDE connection.
#[derive(Debug)]
pub struct RtdeSession {
    host: String,
    port: u16,
    reader: PackageReader<OwnedReadHalf>,
    writer: OwnedWriteHalf,
    state: ClientState,
    version: ProtocolVersion,
    controller: Option<UrControlVersion>,
    reply_timeout: Duration,
    messages: VecDeque<TextMessage>,
    out: Vec<u8>,
}

impl RtdeSession {
    /// Connects (TCP_NODELAY) within `timeout`; `timeout` also bounds each reply.
    pub async fn connect(host: &str, port: u16, timeout: Duration) -> Result<Self> {
        let stream = connect_tcp(host, port, timeout)
            .await
            .map_err(|e| e.at(host, port, "connect"))?;
        let (r, w) = stream.into_split();
        Ok(Self {
            host: host.to_string(),
            port,
            reader: PackageReader::new(r, rtde::check),
            writer: w,
            state: ClientState::Connected,
            version: ProtocolVersion::V1,
            controller: None,
            reply_timeout: timeout,
            messages: VecDeque::new(),
            out: Vec::with_capacity(4096),
        })
    }

    /// Host of the controller.
    pub fn host(&self) -> &str {
        &self.host
    }

    /// Port of the controller.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// The handshake state.
    pub fn state(&self) -> ClientState {
        self.state
    }

    /// The agreed protocol version (V1 until negotiated).
    pub fn protocol_version(&self) -> ProtocolVersion {
        self.version
    }

    /// The controller version, once asked.
    pub fn controller_version(&self) -> Option<UrControlVersion> {
        self.controller
    }

    /// Text messages received so far (the newest 64).
    pub fn messages(&self) -> impl Iterator<Item = &TextMessage> {
        self.messages.iter()
    }

    fn at(&self, step: &'static str) -> impl Fn(Error) -> Error + '_ {
        move |e| e.at(&self.host, self.port, step)
    }

    async fn write_out(&mut self) -> Result<()> {
        self.writer.write_all(&self.out).await?;
        self.out.clear();
        Ok(())
    }

    async fn read_one(&mut self, timeout: Duration) -> Result<ControllerPackage> {
        let pkg = with_timeout(timeout, self.reader.read_package())
            .await?
            .ok_or(Error::Closed { mid_package: false })?;
        let (frame, _) = rtde::parse(&pkg)?;
        ControllerPackage::decode(frame, self.version)
    }

    fn note_message(&mut self, m: TextMessage) {
        tracing::info!(host = %self.host, port = self.port, level = ?m.level, source = %m.source, "controller message: {}", m.message);
        if self.messages.len() == MAX_KEPT_MESSAGES {
            self.messages.pop_front();
        }
        self.messages.push_back(m);
    }

    /// Sends `self.out` and waits for a reply of type `want`. Text messages are kept and
    /// skipped at any point; data packages (still streaming) are skipped; up to
    /// [`MAX_REQUEST_RETRIES`] other packages are tolerated.
    async fn request(&mut self, want: PackageType) -> Result<ControllerPackage> {
        self.write_out().await?;
        let mut others = 0;
        loop {
            let pkg = self.read_one(self.reply_timeout).await?;
            match pkg {
                ControllerPackage::TextMessage(m) => self.note_message(m),
                ControllerPackage::Data(_) => {}
                p if package_type(&p) == Some(want) => return Ok(p),
                p => {
                    others += 1;
                    tracing::debug!(got = %p.name(), want = want.name(), "unexpected package while waiting for a reply");
                    if others >= MAX_REQUEST_RETRIES {
                        return Err(Error::UnexpectedPackage {
                            expected: want.name(),
                            actual: p.name(),
                        });
                    }
                }
            }
        }
    }

    /// Step 1: protocol version 2, falling back to 1 when refused.
    pub async fn negotiate_protocol_version(&mut self) -> Result<ProtocolVersion> {
        let step = "negotiate protocol version";
        for v in [ProtocolVersion::V2, ProtocolVersion::V1] {
            RequestProtocolVersion {
                version: v.as_u16(),
            }
            .encode(&mut self.out)
            .map_err(self.at(step))?;
            let reply = self
                .request(PackageType::RequestProtocolVersion)
                .await
                .map_err(self.at(step))?;
            if let ControllerPackage::ProtocolVersionReply(r) = reply {
                if r.accepted {
                    self.version = v;
                    self.state = ClientState::Negotiated;
                    return Ok(v);
                }
            }
        }
        Err(Error::Refused {
            request: "protocol version 2 and 1",
        }
        .at(&self.host, self.port, step))
    }

    /// Step 2: the controller version (decides the maximum frequency).
    pub async fn get_controller_version(&mut self) -> Result<UrControlVersion> {
        let step = "get controller version";
        GetUrControlVersion
            .encode(&mut self.out)
            .map_err(self.at(step))?;
        match self
            .request(PackageType::GetUrControlVersion)
            .await
            .map_err(self.at(step))?
        {
            ControllerPackage::UrControlVersion(v) => {
                self.controller = Some(v);
                Ok(v)
            }
            p => Err(Error::UnexpectedPackage {
                expected: "GET_URCONTROL_VERSION reply",
                actual: p.name(),
            }
            .at(&self.host, self.port, step)),
        }
    }

    /// Step 3: the output recipe. `frequency` `None` = the controller's maximum (125 Hz CB3,
    /// 500 Hz e-Series); above the maximum, zero, negative or NaN is an error.
    pub async fn setup_outputs<S: AsRef<str>>(
        &mut self,
        names: &[S],
        frequency: Option<f64>,
        policy: NotFoundPolicy,
    ) -> Result<OutputRecipe> {
        let step = "setup outputs";
        let controller = match self.controller {
            Some(c) => c,
            None => self.get_controller_version().await?,
        };
        let max_hz = controller.max_frequency();
        let hz = frequency.unwrap_or(max_hz);
        if !(hz > 0.0 && hz <= max_hz) {
            return Err(Error::InvalidFrequency {
                hz,
                max_hz,
                controller: controller.to_string(),
            }
            .at(&self.host, self.port, step));
        }
        let mut names: Vec<String> = names.iter().map(|n| n.as_ref().to_string()).collect();
        check_names(&names).map_err(self.at(step))?;
        let mut dropped = Vec::new();
        loop {
            SetupOutputs {
                frequency: (self.version == ProtocolVersion::V2).then_some(hz),
                names: names.clone(),
            }
            .encode(&mut self.out)
            .map_err(self.at(step))?;
            let reply = match self
                .request(PackageType::SetupOutputs)
                .await
                .map_err(self.at(step))?
            {
                ControllerPackage::SetupOutputsReply(r) => r,
                p => {
                    return Err(Error::UnexpectedPackage {
                        expected: "CONTROL_PACKAGE_SETUP_OUTPUTS reply",
                        actual: p.name(),
                    }
                    .at(&self.host, self.port, step))
                }
            };
            let missing: Vec<String> = names
                .iter()
                .zip(&reply.types)
                .filter(|(_, t)| **t == FieldStatus::NotFound)
                .map(|(n, _)| n.clone())
                .collect();
            if policy == NotFoundPolicy::Drop && !missing.is_empty() && missing.len() < names.len()
            {
                tracing::warn!(host = %self.host, fields = ?missing, "controller lacks output fields; dropping them");
                names.retain(|n| !missing.contains(n));
                dropped.extend(missing);
                continue;
            }
            let recipe = Recipe::from_reply(&names, &reply.types).map_err(self.at(step))?;
            self.state = ClientState::Configured;
            return Ok(OutputRecipe {
                id: reply.recipe_id,
                recipe,
                frequency: hz,
                dropped,
            });
        }
    }

    /// Step 4: an input recipe. `NOT_FOUND` and `IN_USE` fail naming the fields (registers
    /// 24–47 are the external-client range; 0–23 belong to fieldbuses).
    pub async fn setup_inputs<S: AsRef<str>>(&mut self, names: &[S]) -> Result<InputRecipe> {
        let step = "setup inputs";
        let names: Vec<String> = names.iter().map(|n| n.as_ref().to_string()).collect();
        check_names(&names).map_err(self.at(step))?;
        SetupInputs {
            names: names.clone(),
        }
        .encode(&mut self.out)
        .map_err(self.at(step))?;
        match self
            .request(PackageType::SetupInputs)
            .await
            .map_err(self.at(step))?
        {
            ControllerPackage::SetupInputsReply(r) => {
                let recipe = Recipe::from_reply(&names, &r.types).map_err(self.at(step))?;
                if r.recipe_id == 0 {
                    return Err(Error::BadValue {
                        what: "input recipe id",
                        value: 0,
                    }
                    .at(&self.host, self.port, step));
                }
                Ok(InputRecipe {
                    id: r.recipe_id,
                    recipe,
                })
            }
            p => Err(Error::UnexpectedPackage {
                expected: "CONTROL_PACKAGE_SETUP_INPUTS reply",
                actual: p.name(),
            }
            .at(&self.host, self.port, step)),
        }
    }

    /// Step 5: start streaming.
    pub async fn start(&mut self) -> Result<()> {
        let step = "start";
        Start.encode(&mut self.out).map_err(self.at(step))?;
        match self
            .request(PackageType::Start)
            .await
            .map_err(self.at(step))?
        {
            ControllerPackage::StartReply(r) if r.accepted => {
                self.state = ClientState::Running;
                Ok(())
            }
            _ => Err(Error::Refused { request: "start" }.at(&self.host, self.port, step)),
        }
    }

    /// Pause streaming (data packages still in flight are skipped).
    pub async fn pause(&mut self) -> Result<()> {
        let step = "pause";
        Pause.encode(&mut self.out).map_err(self.at(step))?;
        match self
            .request(PackageType::Pause)
            .await
            .map_err(self.at(step))?
        {
            ControllerPackage::PauseReply(r) if r.accepted => {
                self.state = ClientState::Paused;
                Ok(())
            }
            _ => Err(Error::Refused { request: "pause" }.at(&self.host, self.port, step)),
        }
    }

    /// Sends one input data package (types are checked against the recipe).
    pub async fn send_inputs(&mut self, input: &InputRecipe, values: &[Value]) -> Result<()> {
        let step = "send inputs";
        encode_data(Some(input.id), &input.recipe, values, &mut self.out).map_err(self.at(step))?;
        self.write_out().await.map_err(self.at(step))
    }

    /// Sends a text message to the controller's log (v2 layout when negotiated).
    pub async fn send_message(&mut self, message: &TextMessage) -> Result<()> {
        let step = "send message";
        ClientPackage::TextMessage(message.clone())
            .encode(self.version, &mut self.out)
            .map_err(self.at(step))?;
        self.write_out().await.map_err(self.at(step))
    }

    /// Waits for the next data package and decodes it into `out`, newest first: when a
    /// later whole data package is already buffered, the older one is skipped (as [PY] and
    /// ur_rtde do). Returns the number of packages skipped. No data for `timeout` is an error.
    pub async fn next_data(
        &mut self,
        outputs: &OutputRecipe,
        out: &mut [Value],
        timeout: Duration,
    ) -> Result<u64> {
        self.next_data_each(outputs, out, timeout, None).await
    }

    /// [`RtdeSession::next_data`], and when `each` is given, every package it skips is
    /// decoded too (into `out`) and lent to `each` first, oldest first: a subscriber that
    /// wants every sample (a recording) gets them, the newest still ends in `out`.
    pub async fn next_data_each(
        &mut self,
        outputs: &OutputRecipe,
        out: &mut [Value],
        timeout: Duration,
        mut each: Option<EachSample<'_>>,
    ) -> Result<u64> {
        let step = "stream";
        let mut skipped = 0;
        loop {
            let pkg = with_timeout(timeout, self.reader.read_package())
                .await
                .map_err(self.at(step))?
                .ok_or(Error::Closed { mid_package: false })
                .map_err(self.at(step))?;
            let (frame, _) = rtde::parse(&pkg).map_err(self.at(step))?;
            match frame.package_type() {
                Some(PackageType::DataPackage) => {
                    let newer = self.reader.peek_complete(2) == Some(b'U');
                    if newer && each.is_none() {
                        skipped += 1;
                        continue;
                    }
                    let (id, values) =
                        split_data(frame.payload, self.version >= ProtocolVersion::V2)
                            .map_err(self.at(step))?;
                    rtde::decode_values(id, values, &outputs.recipe, out).map_err(self.at(step))?;
                    if newer {
                        if let Some(f) = each.as_mut() {
                            f(&*out);
                        }
                        skipped += 1;
                        continue;
                    }
                    return Ok(skipped);
                }
                Some(PackageType::TextMessage) => {
                    let m =
                        TextMessage::decode(frame.payload, self.version).map_err(self.at(step))?;
                    self.note_message(m);
                }
                _ => {
                    tracing::debug!(
                        code = frame.code,
                        len = pkg.len() - HEADER_SIZE,
                        "ignoring package while streaming"
                    );
                }
            }
        }
    }

    /// Waits for the connection to close or any package (used while paused to notice a drop).
    pub(crate) async fn wait_readable(&mut self) -> Result<()> {
        let step = "paused";
        match self.reader.read_package().await.map_err(self.at(step))? {
            None => Err(Error::Closed { mid_package: false }.at(&self.host, self.port, step)),
            Some(pkg) => {
                let (frame, _) = rtde::parse(&pkg).map_err(self.at(step))?;
                if frame.package_type() == Some(PackageType::TextMessage) {
                    if let Ok(m) = TextMessage::decode(frame.payload, self.version) {
                        self.note_message(m);
                    }
                }
                Ok(())
            }
        }
    }
}

fn package_type(p: &ControllerPackage) -> Option<PackageType> {
    Some(match p {
        ControllerPackage::ProtocolVersionReply(_) => PackageType::RequestProtocolVersion,
        ControllerPackage::UrControlVersion(_) => PackageType::GetUrControlVersion,
        ControllerPackage::TextMessage(_) => PackageType::TextMessage,
        ControllerPackage::SetupOutputsReply(_) => PackageType::SetupOutputs,
        ControllerPackage::SetupInputsReply(_) => PackageType::SetupInputs,
        ControllerPackage::StartReply(_) => PackageType::Start,
        ControllerPackage::PauseReply(_) => PackageType::Pause,
        ControllerPackage::Data(_) => PackageType::DataPackage,
        ControllerPackage::Unknown { .. } => return None,
    })
}

fn check_names(names: &[String]) -> Result<()> {
    if names.is_empty() {
        return Err(Error::ValueCount {
            required: 1,
            actual: 0,
        });
    }
    if let Some(bad) = names
        .iter()
        .find(|n| n.is_empty() || n.contains(',') || !n.is_ascii())
    {
        return Err(Error::UnknownField { name: bad.clone() });
    }
    let len = rtde::join_names(names).len();
    if len > MAX_NAME_LIST_BYTES {
        return Err(Error::TooLong {
            what: "setup name list",
            len,
            max: MAX_NAME_LIST_BYTES,
        });
    }
    Ok(())
}
