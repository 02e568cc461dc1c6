//! The DDS side of the PX4 link: topic names, QoS, the CDR adapter between `rustdds` and
//! [`crate::fly::px4::msgs`], a participant restricted to one interface, and the check that
//! reports peers that would otherwise fail to match in silence.
//!
//! * Topic names follow PX4's uXRCE-DDS client (`utilities.hpp`, `generate_topic_name`):
//!   `rt/` + optional `<namespace>/` + `fmu/out/...` or `fmu/in/...`; a message whose
//!   `MESSAGE_VERSION` is above 0 gets `_v<N>` (in 1.16 only VehicleStatus: `_v1`).
//! * QoS: PX4's writers (`/fmu/out`) are best effort, transient local, keep last; a reliable
//!   reader would not match them, so every reader here is **best effort** (volatile, keep
//!   last). PX4's readers (`/fmu/in`) are best effort, volatile, keep last; the writers here
//!   are the same. The emulated PX4 of `wac sitl` uses PX4's own QoS ([`px4_out_qos`],
//!   [`px4_in_qos`]).
//! * [`Cdr`] writes samples with the encapsulation `00 01` (CDR little-endian) and reads
//!   every representation, so that a sample in another one is counted and reported instead of
//!   being dropped inside `rustdds` without a word.
//! * [`Participant::problems`] lists what a look at the discovered endpoints finds wrong: a
//!   PX4 message type on a topic of another name (a missing `_v1`, another namespace), one of
//!   the link's topics with another type, or a reliable reader of a topic the link writes
//!   best effort (it never matches).

use std::marker::PhantomData;
use std::net::IpAddr;

use rustdds::no_key::SerializerAdapter;
use rustdds::no_key::{DataReader, DataWriter, Decode, DefaultDecoder, DeserializerAdapter};
use rustdds::policy::{Durability, History, Reliability};
use rustdds::{
    DomainParticipant, DomainParticipantBuilder, Publisher, QosPolicies, QosPolicyBuilder,
    RTPSEntity, RepresentationIdentifier, Subscriber, TopicKind,
};

use crate::error::{Error, Result};
use crate::fly::px4::msgs::{CdrError, MAX_SAMPLE, Px4Msg};

/// The topics of the link, without `rt/` and namespace: (message type, PX4 -> wac?, suffix).
pub const TOPICS: [(&str, bool, &str); 6] = [
    ("VehicleOdometry", true, "fmu/out/vehicle_odometry"),
    ("VehicleStatus", true, "fmu/out/vehicle_status_v1"),
    ("VehicleCommandAck", true, "fmu/out/vehicle_command_ack"),
    ("OffboardControlMode", false, "fmu/in/offboard_control_mode"),
    ("ActuatorMotors", false, "fmu/in/actuator_motors"),
    ("VehicleCommand", false, "fmu/in/vehicle_command"),
];

/// Where the participant lives: domain, namespace and network interface.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DdsOptions {
    /// DDS domain id (PX4's `UXRCE_DDS_DOM_ID`, default 0).
    pub domain_id: u16,
    /// The client's namespace (PX4's `UXRCE_DDS_NS_IDX` / `-n`), empty for none.
    pub namespace: String,
    /// The one local address whose interface the participant uses (loopback by default);
    /// `None`: every interface.
    pub interface: Option<IpAddr>,
}

impl Default for DdsOptions {
    fn default() -> Self {
        DdsOptions {
            domain_id: 0,
            namespace: String::new(),
            interface: Some(IpAddr::from([127, 0, 0, 1])),
        }
    }
}

/// The full DDS topic name of `suffix` (`fmu/out/vehicle_odometry`) in `namespace`.
pub fn topic_name(namespace: &str, suffix: &str) -> String {
    let ns = namespace.trim_matches('/');
    if ns.is_empty() {
        format!("rt/{suffix}")
    } else {
        format!("rt/{ns}/{suffix}")
    }
}

/// The full topic name of message `M` in `namespace`.
pub fn topic_of<M: Px4Msg>(namespace: &str) -> String {
    let suffix = TOPICS
        .iter()
        .find(|(n, _, _)| *n == M::NAME)
        .map_or("", |(_, _, s)| *s);
    topic_name(namespace, suffix)
}

/// QoS of the readers of `/fmu/out` here: best effort (so that PX4's best-effort writers
/// match), volatile, keep last `depth`.
pub fn reader_qos(depth: i32) -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(Reliability::BestEffort)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth })
        .build()
}

/// QoS of the writers to `/fmu/in` here: best effort, volatile, keep last 1 (as PX4's
/// readers).
pub fn writer_qos() -> QosPolicies {
    px4_in_qos()
}

/// PX4's writers of `/fmu/out`: best effort, transient local, keep last 1.
pub fn px4_out_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(Reliability::BestEffort)
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 })
        .build()
}

/// PX4's readers of `/fmu/in`: best effort, volatile, keep last 1.
pub fn px4_in_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(Reliability::BestEffort)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 1 })
        .build()
}

/// A received sample: the message, or why it could not be read.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decoded<M>(pub std::result::Result<M, CdrError>);

/// The `rustdds` adapter for the messages of [`crate::fly::px4::msgs`].
#[derive(Clone, Copy, Debug, Default)]
pub struct Cdr<M>(PhantomData<M>);

/// Every representation a writer might use: all are accepted by `rustdds` and then judged by
/// [`crate::fly::px4::msgs::decode_with`] (only CDR little-endian is read).
const ANY_REPRESENTATION: [RepresentationIdentifier; 8] = [
    RepresentationIdentifier::CDR_LE,
    RepresentationIdentifier::CDR_BE,
    RepresentationIdentifier::PL_CDR_LE,
    RepresentationIdentifier::PL_CDR_BE,
    RepresentationIdentifier::CDR2_LE,
    RepresentationIdentifier::CDR2_BE,
    RepresentationIdentifier::D_CDR2_LE,
    RepresentationIdentifier::D_CDR2_BE,
];

impl<M: Px4Msg> SerializerAdapter<M> for Cdr<M> {
    type Error = CdrError;

    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }

    fn to_bytes(value: &M) -> std::result::Result<rustdds::bytes::Bytes, CdrError> {
        let mut buf = [0u8; MAX_SAMPLE];
        let n = value.encode(&mut buf);
        Ok(rustdds::bytes::Bytes::copy_from_slice(&buf[4..n]))
    }
}

impl<M: Px4Msg> DeserializerAdapter<Decoded<M>> for Cdr<M> {
    type Error = CdrError;
    type Decoded = Decoded<M>;

    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &ANY_REPRESENTATION
    }

    fn transform_decoded(decoded: Decoded<M>) -> Decoded<M> {
        decoded
    }
}

/// The decoder of [`Cdr`].
#[derive(Clone, Copy, Debug, Default)]
pub struct CdrDecoder<M>(PhantomData<M>);

impl<'de, M: Px4Msg> Decode<'de, Decoded<M>> for CdrDecoder<M> {
    type Error = CdrError;

    fn decode_bytes(
        self,
        input_bytes: &'de [u8],
        encoding: RepresentationIdentifier,
    ) -> std::result::Result<Decoded<M>, CdrError> {
        Ok(Decoded(crate::fly::px4::msgs::decode_with(
            &encoding.to_bytes(),
            input_bytes,
        )))
    }
}

impl<M: Px4Msg> DefaultDecoder<Decoded<M>> for Cdr<M> {
    type Decoder = CdrDecoder<M>;
    const DECODER: CdrDecoder<M> = CdrDecoder(PhantomData);
}

/// A reader of message `M`.
pub type Reader<M> = DataReader<Decoded<M>, Cdr<M>>;
/// A writer of message `M`.
pub type Writer<M> = DataWriter<M, Cdr<M>>;

/// A DDS participant with one publisher and one subscriber.
pub struct Participant {
    dp: DomainParticipant,
    publisher: Publisher,
    subscriber: Subscriber,
    namespace: String,
}

impl std::fmt::Debug for Participant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Participant")
            .field("domain", &self.dp.domain_id())
            .field("namespace", &self.namespace)
            .finish()
    }
}

fn dds_err(what: &str, e: impl std::fmt::Debug) -> Error {
    Error::Link(format!("DDS: {what}: {e:?}"))
}

impl Participant {
    /// Join domain `opts.domain_id` on `opts.interface` (every interface if `None`).
    pub fn new(opts: &DdsOptions) -> Result<Participant> {
        let mut b = DomainParticipantBuilder::new(opts.domain_id);
        if let Some(ip) = opts.interface {
            b = b.with_only_networks([ip]);
        }
        let dp = b
            .build()
            .map_err(|e| dds_err(&format!("cannot join domain {}", opts.domain_id), e))?;
        let publisher = dp
            .create_publisher(&writer_qos())
            .map_err(|e| dds_err("cannot create a publisher", e))?;
        let subscriber = dp
            .create_subscriber(&reader_qos(1))
            .map_err(|e| dds_err("cannot create a subscriber", e))?;
        Ok(Participant {
            dp,
            publisher,
            subscriber,
            namespace: opts.namespace.clone(),
        })
    }

    /// The namespace of the topics.
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// The full topic name of `M` here.
    pub fn topic_of<M: Px4Msg>(&self) -> String {
        topic_of::<M>(&self.namespace)
    }

    fn topic<M: Px4Msg>(&self, name: &str, qos: &QosPolicies) -> Result<rustdds::Topic> {
        self.dp
            .create_topic(
                name.to_string(),
                M::DDS_TYPE.to_string(),
                qos,
                TopicKind::NoKey,
            )
            .map_err(|e| dds_err(&format!("cannot create topic {name}"), e))
    }

    /// A writer of `M` on its topic with `qos`.
    pub fn writer<M: Px4Msg>(&self, qos: &QosPolicies) -> Result<Writer<M>> {
        self.writer_on::<M>(&self.topic_of::<M>(), qos)
    }

    /// A writer of `M` on the topic `name` (tests: a wrongly named topic).
    pub fn writer_on<M: Px4Msg>(&self, name: &str, qos: &QosPolicies) -> Result<Writer<M>> {
        let topic = self.topic::<M>(name, qos)?;
        self.publisher
            .create_datawriter_no_key::<M, Cdr<M>>(&topic, Some(qos.clone()))
            .map_err(|e| dds_err(&format!("cannot create a writer of {name}"), e))
    }

    /// A reader of `M` on its topic with `qos`.
    pub fn reader<M: Px4Msg>(&self, qos: &QosPolicies) -> Result<Reader<M>> {
        let name = self.topic_of::<M>();
        let topic = self.topic::<M>(&name, qos)?;
        self.subscriber
            .create_datareader_no_key::<Decoded<M>, Cdr<M>>(&topic, Some(qos.clone()))
            .map_err(|e| dds_err(&format!("cannot create a reader of {name}"), e))
    }

    /// Whether a remote writer of topic `name` has been discovered.
    pub fn matched_writers(&self, name: &str) -> bool {
        let ours = self.dp.guid().prefix;
        self.dp.discovered_writers().iter().any(|w| {
            w.writer_proxy.remote_writer_guid.prefix != ours
                && w.publication_topic_data.topic_name == name
        })
    }

    /// Remote readers of each of the link's topics that `px4_side` writes, as (topic, count).
    pub fn matched_readers(&self, px4_side: bool) -> Vec<(String, usize)> {
        let ours = self.dp.guid().prefix;
        let readers = self.dp.discovered_readers();
        TOPICS
            .iter()
            .filter(|(_, out, _)| *out == px4_side)
            .map(|(_, _, s)| {
                let name = topic_name(&self.namespace, s);
                let n = readers
                    .iter()
                    .filter(|r| {
                        r.reader_proxy.remote_reader_guid.prefix != ours
                            && r.subscription_topic_data.topic_name == name
                    })
                    .count();
                (name, n)
            })
            .collect()
    }

    /// What is wrong with the remote endpoints discovered so far, one line each, as seen by
    /// the side that writes `/fmu/in` (`px4_side` false: `wac fly`) or `/fmu/out` (`px4_side`
    /// true: the emulated PX4):
    ///
    /// * a writer or reader of one of the link's message types on a topic of another name (a
    ///   missing or wrong `_v<N>`, another namespace, a missing `rt/`): it would never match;
    /// * an endpoint on one of the link's topic names with another DDS type;
    /// * a reliable reader of a topic this side writes best effort: it never matches.
    ///
    /// Each line names the topic and the type; the caller reports each once.
    pub fn problems(&self, px4_side: bool) -> Vec<String> {
        let ours = self.dp.guid().prefix;
        let mut out = Vec::new();
        let expected: Vec<(String, String, bool)> = TOPICS
            .iter()
            .map(|(ty, from_px4, s)| {
                (
                    topic_name(&self.namespace, s),
                    format!("px4_msgs::msg::dds_::{ty}_"),
                    *from_px4,
                )
            })
            .collect();
        let mut check = |kind: &str, topic: &str, ty: &str, reliable: bool, is_reader: bool| {
            let by_name = expected.iter().find(|(n, _, _)| n == topic);
            let by_type = expected.iter().find(|(_, t, _)| t == ty);
            match (by_name, by_type) {
                (Some((n, t, _)), _) if t != ty => out.push(format!(
                    "a remote {kind} of '{n}' has type '{ty}', expected '{t}': they will not match"
                )),
                (None, Some((n, t, _))) => out.push(format!(
                    "a remote {kind} of {t} is on topic '{topic}', expected '{n}' \
                     (namespace '{}', PX4 {}): it will not match",
                    self.namespace,
                    crate::fly::px4::layout::PX4_RELEASE
                )),
                (Some((n, _, from_px4)), _) if is_reader && reliable && *from_px4 == px4_side => {
                    out.push(format!(
                        "a remote reader of '{n}' asks for RELIABLE; this side writes it \
                         BEST_EFFORT (as PX4 does): it will not match"
                    ))
                }
                _ => {}
            }
        };
        for r in self.dp.discovered_readers() {
            if r.reader_proxy.remote_reader_guid.prefix == ours {
                continue;
            }
            let d = &r.subscription_topic_data;
            let reliable = matches!(d.qos().reliability(), Some(Reliability::Reliable { .. }));
            check("reader", d.topic_name(), d.type_name(), reliable, true);
        }
        for w in self.dp.discovered_writers() {
            if w.writer_proxy.remote_writer_guid.prefix == ours {
                continue;
            }
            let d = &w.publication_topic_data;
            check("writer", &d.topic_name, &d.type_name, false, false);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fly::px4::msgs::{
        ActuatorMotors, OffboardControlMode, VehicleCommand, VehicleCommandAck, VehicleOdometry,
        VehicleStatus,
    };

    #[test]
    fn topic_names_follow_px4() {
        assert_eq!(
            topic_of::<VehicleOdometry>(""),
            "rt/fmu/out/vehicle_odometry"
        );
        assert_eq!(
            topic_of::<VehicleStatus>("/drone1/"),
            "rt/drone1/fmu/out/vehicle_status_v1"
        );
        assert_eq!(
            topic_of::<VehicleCommandAck>(""),
            "rt/fmu/out/vehicle_command_ack"
        );
        assert_eq!(
            topic_of::<OffboardControlMode>("x"),
            "rt/x/fmu/in/offboard_control_mode"
        );
        assert_eq!(topic_of::<ActuatorMotors>(""), "rt/fmu/in/actuator_motors");
        assert_eq!(topic_of::<VehicleCommand>(""), "rt/fmu/in/vehicle_command");
        // The version suffix is the .msg's MESSAGE_VERSION.
        for (ty, _, suffix) in TOPICS {
            let v = crate::fly::px4::layout::layout_of(ty).unwrap().version;
            assert_eq!(
                suffix.ends_with(&format!("_v{v}")),
                v > 0,
                "{ty}: {suffix}, version {v}"
            );
        }
    }

    #[test]
    fn the_adapter_writes_cdr_le_and_reads_only_it() {
        let m = OffboardControlMode::direct_actuator(42);
        let body = <Cdr<OffboardControlMode> as SerializerAdapter<_>>::to_bytes(&m).unwrap();
        assert_eq!(body.len(), 15);
        assert_eq!(
            <Cdr<OffboardControlMode> as SerializerAdapter<_>>::output_encoding(),
            RepresentationIdentifier::CDR_LE
        );
        let d = CdrDecoder::<OffboardControlMode>::default();
        let ok = d
            .decode_bytes(&body, RepresentationIdentifier::CDR_LE)
            .unwrap();
        assert_eq!(ok, Decoded(Ok(m)));
        let be = d
            .decode_bytes(&body, RepresentationIdentifier::CDR_BE)
            .unwrap();
        assert_eq!(be, Decoded(Err(CdrError::Encoding([0, 0]))));
    }
}
