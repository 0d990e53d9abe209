//! Dashboard commands: one text line each, ending in `\n`.
//!
//! The whole command set of a CB3 / e-Series dashboard server (UR's "Dashboard Server"
//! documents; URCL `dashboard_client_implementation_g5.cpp` for the version each appeared in),
//! each a typed variant. Commands that take an argument hold it checked: a text argument is
//! one line ([`DashboardText`]), so nothing a caller passes can become a second command.
//!
//! # Format
//! `keyword` or `keyword argument`, then `\n`: `load /programs/hp.urp\n`, `popup Hello\n`.

use crate::error::{Error, Result};

/// The longest text argument accepted (bytes). The mock's server reads lines of up to 4096
/// bytes; a real program path or popup text is far shorter.
pub const MAX_ARGUMENT: usize = 1024;

/// A text argument: a program or installation file, a popup text, a log message, a
/// directory. Trimmed, not empty, at most [`MAX_ARGUMENT`] bytes, and without line breaks or
/// other control characters: a newline would end the command and start another.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct DashboardText(String);

impl DashboardText {
    /// Checks `text` as the argument of `command` (named in the error).
    pub fn new(command: &'static str, text: &str) -> Result<Self> {
        let bad = |reason: String| Error::BadArgument {
            command,
            argument: text.to_string(),
            reason,
        };
        let t = text.trim();
        if t.is_empty() {
            return Err(bad("is empty".into()));
        }
        if let Some(c) = t.chars().find(|c| *c == '\n' || *c == '\r') {
            return Err(bad(format!(
                "holds a line break ({}), which would end the command and send the rest as \
                 another one",
                c.escape_default()
            )));
        }
        if let Some(c) = t.chars().find(|c| c.is_control()) {
            return Err(bad(format!(
                "holds the control character {}",
                c.escape_unicode()
            )));
        }
        if t.len() > MAX_ARGUMENT {
            return Err(bad(format!(
                "is {} bytes long, at most {MAX_ARGUMENT} are sent",
                t.len()
            )));
        }
        Ok(Self(t.to_string()))
    }

    /// The text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for DashboardText {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// A word argument from a closed set: parsed case-insensitively, sent in lower case.
macro_rules! word_enum {
    ($(#[$m:meta])* $name:ident, $what:literal { $($(#[$vm:meta])* $v:ident => $word:literal),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name {
            $($(#[$vm])* $v,)+
        }

        impl $name {
            /// Every value.
            pub const ALL: &'static [$name] = &[$($name::$v),+];

            /// The word as a command argument (lower case).
            pub const fn word(self) -> &'static str {
                match self {
                    $($name::$v => $word,)+
                }
            }

            /// The word as a controller prints it in replies (upper case).
            pub fn upper(self) -> String {
                self.word().to_ascii_uppercase()
            }

            /// Parses the word in any case.
            pub fn from_word(word: &str) -> Option<Self> {
                Self::ALL
                    .iter()
                    .copied()
                    .find(|v| v.word().eq_ignore_ascii_case(word.trim()))
            }

            /// What the argument is, for error messages: the words allowed.
            pub fn expected() -> String {
                let words: Vec<_> = Self::ALL.iter().map(|v| v.word()).collect();
                format!("{} ({})", $what, words.join(", "))
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.word())
            }
        }
    };
}

word_enum!(
    /// A PolyScope user role (`setUserRole`, `getUserRole`; CB3 from 3.1).
    UserRole, "a user role" {
        /// Full access.
        Programmer => "programmer",
        /// Run programs only.
        Operator => "operator",
        /// No password protection.
        None => "none",
        /// The pendant locked.
        Locked => "locked",
        /// Restricted operator.
        Restricted => "restricted",
    }
);

word_enum!(
    /// The e-Series operational mode (`set operational mode`, `get operational mode`).
    OperationalMode, "an operational mode" {
        /// Manual: reduced speed, the pendant's enabling device.
        Manual => "manual",
        /// Automatic.
        Automatic => "automatic",
    }
);

word_enum!(
    /// What a flight report covers (`generate flight report`, CB3 3.13 / e-Series 5.8).
    FlightReport, "a report type" {
        /// The controller's data.
        Controller => "controller",
        /// The software's data.
        Software => "software",
        /// Both.
        System => "system",
    }
);

/// A dashboard command. The version after each is the first CB3 / e-Series software that
/// knows it ("e-Series only": no CB3 has it); an older controller answers
/// `could not understand: '...'`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum DashboardCommand {
    /// `load <program.urp>`: load a program (1.4 / 5.0).
    Load(DashboardText),
    /// `play`: start the loaded program (1.4 / 5.0).
    Play,
    /// `stop`: stop the running program (1.4 / 5.0).
    Stop,
    /// `pause` (1.4 / 5.0).
    Pause,
    /// `quit`: the server closes this connection (1.4 / 5.0).
    Quit,
    /// `shutdown`: the controller turns itself off (1.4 / 5.0).
    Shutdown,
    /// `running`: whether a program runs (1.6 / 5.0).
    Running,
    /// `robotmode` (1.6 / 5.0).
    RobotMode,
    /// `get loaded program` (1.6 / 5.0).
    GetLoadedProgram,
    /// `popup <text>`: a popup on the pendant (1.6 / 5.0).
    Popup(DashboardText),
    /// `close popup` (1.6 / 5.0).
    ClosePopup,
    /// `addToLog <text>`: a line in the controller's log (1.8 / 5.0).
    AddToLog(DashboardText),
    /// `isProgramSaved` (1.8 / 5.0).
    IsProgramSaved,
    /// `programState` (1.8 / 5.0).
    ProgramState,
    /// `PolyscopeVersion` (1.8 / 5.0).
    PolyscopeVersion,
    /// `version`: the software version number (e-Series only).
    Version,
    /// `setUserRole <role>` (CB3 only, 3.1).
    SetUserRole(UserRole),
    /// `getUserRole` (CB3 only, 3.1).
    GetUserRole,
    /// `power on` (3.0 / 5.0).
    PowerOn,
    /// `power off` (3.0 / 5.0).
    PowerOff,
    /// `brake release` (3.0 / 5.0).
    BrakeRelease,
    /// `safetymode` (3.0 / 5.0).
    SafetyMode,
    /// `safetystatus` (e-Series only, 5.4).
    SafetyStatus,
    /// `unlock protective stop` (3.1 / 5.0).
    UnlockProtectiveStop,
    /// `close safety popup` (3.1 / 5.0).
    CloseSafetyPopup,
    /// `load installation <file.installation>` (3.2 / 5.0).
    LoadInstallation(DashboardText),
    /// `restart safety`: powers the arm off and restarts the safety system (3.7 / 5.1).
    RestartSafety,
    /// `get operational mode` (e-Series only, 5.6).
    GetOperationalMode,
    /// `set operational mode <mode>` (e-Series only, 5.0).
    SetOperationalMode(OperationalMode),
    /// `clear operational mode`: the pendant decides the mode again (e-Series only, 5.0).
    ClearOperationalMode,
    /// `is in remote control` (e-Series only, 5.6).
    IsInRemoteControl,
    /// `get serial number` (3.12 / 5.6).
    GetSerialNumber,
    /// `get robot model` (3.12 / 5.6).
    GetRobotModel,
    /// `generate flight report <type>`: can take minutes (3.13 / 5.8).
    GenerateFlightReport(FlightReport),
    /// `generate support file <directory>`: can take minutes (3.13 / 5.8).
    GenerateSupportFile(DashboardText),
    /// `saveLog`: flush the log to disk (3.13 / 5.8).
    SaveLog,
}

/// Every command's keyword, longest first where one begins another (`load installation`
/// before `load`), so a line is matched by its whole keyword.
pub const KEYWORDS: [&str; 36] = [
    "load installation",
    "load",
    "play",
    "stop",
    "pause",
    "quit",
    "shutdown",
    "running",
    "robotmode",
    "get loaded program",
    "popup",
    "close popup",
    "addToLog",
    "isProgramSaved",
    "programState",
    "PolyscopeVersion",
    "version",
    "setUserRole",
    "getUserRole",
    "power on",
    "power off",
    "brake release",
    "safetymode",
    "safetystatus",
    "unlock protective stop",
    "close safety popup",
    "restart safety",
    "get operational mode",
    "set operational mode",
    "clear operational mode",
    "is in remote control",
    "get serial number",
    "get robot model",
    "generate flight report",
    "generate support file",
    "saveLog",
];

impl DashboardCommand {
    /// The command's keyword as the server expects it (no argument, no newline).
    pub const fn name(&self) -> &'static str {
        match self {
            Self::Load(_) => "load",
            Self::Play => "play",
            Self::Stop => "stop",
            Self::Pause => "pause",
            Self::Quit => "quit",
            Self::Shutdown => "shutdown",
            Self::Running => "running",
            Self::RobotMode => "robotmode",
            Self::GetLoadedProgram => "get loaded program",
            Self::Popup(_) => "popup",
            Self::ClosePopup => "close popup",
            Self::AddToLog(_) => "addToLog",
            Self::IsProgramSaved => "isProgramSaved",
            Self::ProgramState => "programState",
            Self::PolyscopeVersion => "PolyscopeVersion",
            Self::Version => "version",
            Self::SetUserRole(_) => "setUserRole",
            Self::GetUserRole => "getUserRole",
            Self::PowerOn => "power on",
            Self::PowerOff => "power off",
            Self::BrakeRelease => "brake release",
            Self::SafetyMode => "safetymode",
            Self::SafetyStatus => "safetystatus",
            Self::UnlockProtectiveStop => "unlock protective stop",
            Self::CloseSafetyPopup => "close safety popup",
            Self::LoadInstallation(_) => "load installation",
            Self::RestartSafety => "restart safety",
            Self::GetOperationalMode => "get operational mode",
            Self::SetOperationalMode(_) => "set operational mode",
            Self::ClearOperationalMode => "clear operational mode",
            Self::IsInRemoteControl => "is in remote control",
            Self::GetSerialNumber => "get serial number",
            Self::GetRobotModel => "get robot model",
            Self::GenerateFlightReport(_) => "generate flight report",
            Self::GenerateSupportFile(_) => "generate support file",
            Self::SaveLog => "saveLog",
        }
    }

    /// The argument as sent, if the command takes one.
    pub fn argument(&self) -> Option<&str> {
        match self {
            Self::Load(t)
            | Self::Popup(t)
            | Self::AddToLog(t)
            | Self::LoadInstallation(t)
            | Self::GenerateSupportFile(t) => Some(t.as_str()),
            Self::SetUserRole(r) => Some(r.word()),
            Self::SetOperationalMode(m) => Some(m.word()),
            Self::GenerateFlightReport(k) => Some(k.word()),
            _ => None,
        }
    }

    /// The command as the server expects it: keyword and argument, without newline.
    pub fn as_text(&self) -> String {
        match self.argument() {
            Some(a) => format!("{} {a}", self.name()),
            None => self.name().to_string(),
        }
    }

    /// The line to send, with its newline.
    pub fn to_line(&self) -> String {
        format!("{}\n", self.as_text())
    }

    /// Builds the command of `keyword` (one of [`KEYWORDS`], exactly) with `argument`; a
    /// missing, surplus or invalid argument is an error naming the command.
    pub fn build(keyword: &str, argument: Option<&str>) -> Result<Self> {
        let name: &'static str = KEYWORDS
            .iter()
            .copied()
            .find(|k| *k == keyword)
            .ok_or_else(|| Error::UnknownCommand(keyword.to_string()))?;
        let argument = argument.map(str::trim).filter(|a| !a.is_empty());
        let needs = |what: String| Error::BadArgument {
            command: name,
            argument: String::new(),
            reason: format!("the argument is missing: `{name}` needs {what}"),
        };
        let text = |what: &str| match argument {
            Some(a) => DashboardText::new(name, a),
            None => Err(needs(what.to_string())),
        };
        fn word<T>(
            name: &'static str,
            argument: Option<&str>,
            parse: fn(&str) -> Option<T>,
            expected: String,
        ) -> Result<T> {
            let Some(a) = argument else {
                return Err(Error::BadArgument {
                    command: name,
                    argument: String::new(),
                    reason: format!("the argument is missing: `{name}` needs {expected}"),
                });
            };
            parse(a).ok_or_else(|| Error::BadArgument {
                command: name,
                argument: a.to_string(),
                reason: format!("is not {expected}"),
            })
        }
        let cmd = match name {
            "load" => Self::Load(text("a program file (.urp)")?),
            "popup" => Self::Popup(text("the text to show")?),
            "addToLog" => Self::AddToLog(text("the message to log")?),
            "load installation" => {
                Self::LoadInstallation(text("an installation file (.installation)")?)
            }
            "generate support file" => {
                Self::GenerateSupportFile(text("the directory to write the file to")?)
            }
            "setUserRole" => Self::SetUserRole(word(
                name,
                argument,
                UserRole::from_word,
                UserRole::expected(),
            )?),
            "set operational mode" => Self::SetOperationalMode(word(
                name,
                argument,
                OperationalMode::from_word,
                OperationalMode::expected(),
            )?),
            "generate flight report" => Self::GenerateFlightReport(word(
                name,
                argument,
                FlightReport::from_word,
                FlightReport::expected(),
            )?),
            _ => {
                if let Some(a) = argument {
                    return Err(Error::BadArgument {
                        command: name,
                        argument: a.to_string(),
                        reason: format!("is one too many: `{name}` takes no argument"),
                    });
                }
                Self::plain(name).ok_or_else(|| Error::UnknownCommand(name.to_string()))?
            }
        };
        Ok(cmd)
    }

    /// The command of an argument-less keyword.
    fn plain(name: &str) -> Option<Self> {
        Some(match name {
            "play" => Self::Play,
            "stop" => Self::Stop,
            "pause" => Self::Pause,
            "quit" => Self::Quit,
            "shutdown" => Self::Shutdown,
            "running" => Self::Running,
            "robotmode" => Self::RobotMode,
            "get loaded program" => Self::GetLoadedProgram,
            "close popup" => Self::ClosePopup,
            "isProgramSaved" => Self::IsProgramSaved,
            "programState" => Self::ProgramState,
            "PolyscopeVersion" => Self::PolyscopeVersion,
            "version" => Self::Version,
            "getUserRole" => Self::GetUserRole,
            "power on" => Self::PowerOn,
            "power off" => Self::PowerOff,
            "brake release" => Self::BrakeRelease,
            "safetymode" => Self::SafetyMode,
            "safetystatus" => Self::SafetyStatus,
            "unlock protective stop" => Self::UnlockProtectiveStop,
            "close safety popup" => Self::CloseSafetyPopup,
            "restart safety" => Self::RestartSafety,
            "get operational mode" => Self::GetOperationalMode,
            "clear operational mode" => Self::ClearOperationalMode,
            "is in remote control" => Self::IsInRemoteControl,
            "get serial number" => Self::GetSerialNumber,
            "get robot model" => Self::GetRobotModel,
            "saveLog" => Self::SaveLog,
            _ => return None,
        })
    }

    /// One of each command, with example arguments: for tests that must cover the whole set.
    pub fn examples() -> Vec<Self> {
        KEYWORDS
            .iter()
            .map(|k| {
                let arg = match *k {
                    "load" => Some("/programs/hpreach.urp"),
                    "load installation" => Some("default.installation"),
                    "popup" | "addToLog" => Some("hpreach says hello"),
                    "setUserRole" => Some("operator"),
                    "set operational mode" => Some("automatic"),
                    "generate flight report" => Some("system"),
                    "generate support file" => Some("/programs"),
                    _ => None,
                };
                Self::build(k, arg).expect("every keyword builds with its example")
            })
            .collect()
    }

    /// Parses a received line as a server does: the keyword exactly, then its argument
    /// (surrounding whitespace and `\r\n` ignored). An unknown keyword is
    /// [`Error::UnknownCommand`]; a bad argument [`Error::BadArgument`].
    pub fn from_line(line: &str) -> Result<Self> {
        let l = line.trim();
        for k in KEYWORDS {
            if l == k {
                return Self::build(k, None);
            }
            if let Some(rest) = l.strip_prefix(k).and_then(|r| r.strip_prefix(' ')) {
                return Self::build(k, Some(rest));
            }
        }
        Err(Error::UnknownCommand(l.to_string()))
    }

    /// Parses what a person types: the keyword case-insensitively, `-`/`_` as spaces, with
    /// or without its spaces (`power-on`, `programstate`, `polyscope-version`, `add-to-log`),
    /// then the argument exactly as typed (`load /programs/My Program.urp`).
    pub fn from_user(text: &str) -> Result<Self> {
        // Words with their byte offsets, so the argument keeps its spelling and spacing.
        let mut words = Vec::new();
        let mut start = None;
        for (i, c) in text.char_indices() {
            match (c.is_whitespace(), start) {
                (true, Some(s)) => {
                    words.push((s, i));
                    start = None;
                }
                (false, None) => start = Some(i),
                _ => {}
            }
        }
        if let Some(s) = start {
            words.push((s, text.len()));
        }
        let squash = |s: &str| -> String {
            s.chars()
                .filter(|c| !c.is_whitespace() && *c != '-' && *c != '_')
                .flat_map(char::to_lowercase)
                .collect()
        };
        // The longest keyword the first words spell.
        let mut best: Option<(&'static str, usize)> = None;
        for n in 1..=words.len() {
            // A word of only `-` or `_` spells no part of a keyword: it belongs to the
            // argument (`popup _` is a popup saying "_", not a bare popup).
            let (s, e) = words[n - 1];
            if n > 1 && squash(&text[s..e]).is_empty() {
                break;
            }
            let typed = squash(&text[..e]);
            if let Some(k) = KEYWORDS.iter().find(|k| squash(k) == typed) {
                best = Some((k, n));
            }
        }
        let Some((keyword, n)) = best else {
            return Err(Error::UnknownCommand(text.trim().to_string()));
        };
        let rest = text[words[n - 1].1..].trim();
        Self::build(keyword, (!rest.is_empty()).then_some(rest))
    }
}

impl std::fmt::Display for DashboardCommand {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.as_text())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn every_keyword_builds_and_names_itself() {
        let all = DashboardCommand::examples();
        assert_eq!(all.len(), KEYWORDS.len());
        for (c, k) in all.iter().zip(KEYWORDS) {
            assert_eq!(c.name(), k);
            assert_eq!(DashboardCommand::from_line(&c.to_line()).unwrap(), *c);
            assert_eq!(DashboardCommand::from_user(&c.as_text()).unwrap(), *c);
        }
        // A keyword that begins another is matched whole.
        assert_eq!(
            DashboardCommand::from_line("load installation default.installation\n").unwrap(),
            DashboardCommand::LoadInstallation(
                DashboardText::new("load installation", "default.installation").unwrap()
            )
        );
        assert_eq!(
            DashboardCommand::from_line("load installation.urp").unwrap(),
            DashboardCommand::Load(DashboardText::new("load", "installation.urp").unwrap())
        );
    }

    #[test]
    fn people_type_keywords_loosely_and_arguments_exactly() {
        let c = |t: &str| DashboardCommand::from_user(t).unwrap();
        assert_eq!(c("power-on"), DashboardCommand::PowerOn);
        assert_eq!(c("programstate"), DashboardCommand::ProgramState);
        assert_eq!(c("polyscope-version"), DashboardCommand::PolyscopeVersion);
        assert_eq!(
            c("Load  /programs/My  Program.urp "),
            DashboardCommand::Load(
                DashboardText::new("load", "/programs/My  Program.urp").unwrap()
            )
        );
        assert_eq!(
            c("add-to-log Started a bench"),
            DashboardCommand::AddToLog(DashboardText::new("addToLog", "Started a bench").unwrap())
        );
        assert_eq!(
            c("set_operational_mode MANUAL"),
            DashboardCommand::SetOperationalMode(OperationalMode::Manual)
        );
        assert!(matches!(
            DashboardCommand::from_user("explode"),
            Err(Error::UnknownCommand(_))
        ));
        assert!(DashboardCommand::from_line("Play").is_err());
    }

    #[test]
    fn missing_surplus_and_wrong_arguments_are_errors_that_say_what_is_needed() {
        let err = |t: &str| DashboardCommand::from_user(t).unwrap_err().to_string();
        assert_eq!(
            err("load"),
            "dashboard command \"load\": the argument is missing: `load` needs a program file (.urp)"
        );
        assert_eq!(
            err("play now"),
            "dashboard command \"play\": argument \"now\" is one too many: `play` takes no argument"
        );
        assert_eq!(
            err("setUserRole wizard"),
            "dashboard command \"setUserRole\": argument \"wizard\" is not a user role \
             (programmer, operator, none, locked, restricted)"
        );
        assert!(err(&format!("popup {}", "x".repeat(MAX_ARGUMENT + 1))).contains("at most 1024"));
        assert!(err("popup bell\u{7}").contains("control character"));
    }

    #[test]
    fn a_newline_in_an_argument_is_refused_not_sent_as_a_second_command() {
        for text in ["a.urp\nshutdown", "a.urp\rshutdown", "a.urp\r\nshutdown"] {
            let e = DashboardText::new("load", text).unwrap_err();
            assert!(
                matches!(
                    e,
                    Error::BadArgument {
                        command: "load",
                        ..
                    }
                ),
                "{e}"
            );
            assert!(e.to_string().contains("line break"), "{e}");
            assert!(DashboardCommand::build("popup", Some(text)).is_err());
            assert!(DashboardCommand::from_user(&format!("load {text}")).is_err());
        }
    }

    fn any_command() -> impl Strategy<Value = DashboardCommand> {
        // Text without control characters, surrounded by anything the trim removes.
        let text = "[^\\p{Cc}]{1,40}".prop_filter("not only spaces", |s| !s.trim().is_empty());
        (0..KEYWORDS.len(), text, 0usize..5).prop_map(|(i, t, w)| {
            let k = KEYWORDS[i];
            let arg = match k {
                "setUserRole" => Some(UserRole::ALL[w % UserRole::ALL.len()].word().to_string()),
                "set operational mode" => {
                    Some(OperationalMode::ALL[w % OperationalMode::ALL.len()].upper())
                }
                "generate flight report" => Some(
                    FlightReport::ALL[w % FlightReport::ALL.len()]
                        .word()
                        .to_string(),
                ),
                "load" | "popup" | "addToLog" | "load installation" | "generate support file" => {
                    Some(t)
                }
                _ => None,
            };
            DashboardCommand::build(k, arg.as_deref()).unwrap()
        })
    }

    proptest! {
        #[test]
        fn lines_round_trip(c in any_command()) {
            let line = c.to_line();
            prop_assert_eq!(line.matches('\n').count(), 1);
            prop_assert!(line.ends_with('\n'));
            prop_assert_eq!(DashboardCommand::from_line(&line).unwrap(), c.clone());
            prop_assert_eq!(DashboardCommand::from_user(&c.as_text()).unwrap(), c);
        }

        #[test]
        fn no_text_makes_a_line_with_two_commands(
            a in "\\PC*\\S",
            nl in "\n|\r|\r\n",
            b in "\\S\\PC*",
        ) {
            let s = format!("{a}{nl}{b}");
            prop_assert!(DashboardText::new("popup", &s).is_err());
            let typed = format!("popup {s}");
            prop_assert!(DashboardCommand::from_user(&typed).is_err());
        }

        #[test]
        fn accepted_texts_are_one_line(s in "\\PC*[\r\n]?\\PC*") {
            if let Ok(t) = DashboardText::new("popup", &s) {
                prop_assert!(!t.as_str().contains(['\n', '\r']));
            }
        }
    }
}
