//! The recording's channels: the topics of the server's own records ([`Topic`], each with its schema where
//! it has one) and the topics of the links' frames ([`link_topic`], [`decoded_topic`]).

use schemars::{JsonSchema, SchemaGenerator, generate::SchemaSettings};

use super::format::{LogJson, PoseInFrame};

/// Direction of a frame on a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Received by the server.
    Rx,
    /// Sent by the server.
    Tx,
}

impl Direction {
    pub(super) fn as_str(self) -> &'static str {
        match self {
            Direction::Rx => "rx",
            Direction::Tx => "tx",
        }
    }
}

/// A recording's topics of its own records (not frames): every file has all of them, registered at
/// creation in this order, even when empty.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// `/truth`: the vehicle's pose (foxglove.PoseInFrame).
    Truth,
    /// `/truth/state`: the full ground truth.
    TruthState,
    /// `/target`: the ground target's mark (foxglove.PoseInFrame).
    Target,
    /// `/sensors/imu`.
    Imu,
    /// `/sensors/mag`.
    Mag,
    /// `/sensors/baro`.
    Baro,
    /// `/sensors/range`.
    Range,
    /// `/sensors/camera`.
    Camera,
    /// `/sensors/gps`.
    Gps,
    /// `/motors`: every HIL_ACTUATOR_CONTROLS received and the server's verdict.
    Motors,
    /// `/events`: the server's reports (foxglove.Log).
    Events,
    /// `/sim_control`: each sim-control command and its outcome.
    SimControl,
}

impl Topic {
    /// Every topic, in registration order (that of the declaration).
    pub const ALL: [Topic; 12] = [
        Topic::Truth,
        Topic::TruthState,
        Topic::Target,
        Topic::Imu,
        Topic::Mag,
        Topic::Baro,
        Topic::Range,
        Topic::Camera,
        Topic::Gps,
        Topic::Motors,
        Topic::Events,
        Topic::SimControl,
    ];

    /// The topic's name in the file.
    pub fn name(self) -> &'static str {
        match self {
            Topic::Truth => "/truth",
            Topic::TruthState => "/truth/state",
            Topic::Target => "/target",
            Topic::Imu => "/sensors/imu",
            Topic::Mag => "/sensors/mag",
            Topic::Baro => "/sensors/baro",
            Topic::Range => "/sensors/range",
            Topic::Camera => "/sensors/camera",
            Topic::Gps => "/sensors/gps",
            Topic::Motors => "/motors",
            Topic::Events => "/events",
            Topic::SimControl => "/sim_control",
        }
    }

    /// The schema of its channel, if it has one: Foxglove's well-known schemas by their names, as JSON
    /// Schema derived from the record types that carry them.
    pub(super) fn schema(self) -> Option<Schema> {
        match self {
            Topic::Truth | Topic::Target => Some(Schema::of::<PoseInFrame>()),
            Topic::Events => Some(Schema::of::<LogJson>()),
            _ => None,
        }
    }
}

/// The topic of link `link`'s raw frames in `direction`: `/link/{link}/{rx,tx}`.
pub fn link_topic(link: &str, direction: Direction) -> String {
    format!("/link/{link}/{}", direction.as_str())
}

/// The topic of the decoded copies of `message` frames of link `link` in `direction`:
/// `/mavlink/{link}/{rx,tx}/{MESSAGE}`.
pub(super) fn decoded_topic(link: &str, direction: Direction, message: &str) -> String {
    format!("/mavlink/{link}/{}/{message}", direction.as_str())
}

/// A channel's schema: its name and its JSON Schema.
pub(super) struct Schema {
    /// The schema's name, the record type's schema name (Foxglove recognises its well-known schemas by it).
    pub(super) name: String,
    /// The JSON Schema document.
    pub(super) json: Vec<u8>,
}

impl Schema {
    /// The JSON Schema of `T` (subschemas inline, as a single document), under `T`'s schema name.
    fn of<T: JsonSchema>() -> Schema {
        let generator =
            SchemaGenerator::new(SchemaSettings::draft07().with(|s| s.inline_subschemas = true));
        let schema = generator.into_root_schema_for::<T>();
        Schema {
            name: T::schema_name().into_owned(),
            json: serde_json::to_vec(&schema).expect("a JSON Schema serialises"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_topics_are_listed_in_the_order_of_their_channels() {
        for (i, topic) in Topic::ALL.into_iter().enumerate() {
            assert_eq!(topic as usize, i, "{topic:?}");
        }
    }

    #[test]
    fn the_foxglove_schemas_describe_their_records() {
        let pose = Topic::Truth.schema().expect("a schema");
        assert_eq!(pose.name, "foxglove.PoseInFrame");
        let pose: serde_json::Value = serde_json::from_slice(&pose.json).expect("JSON");
        assert_eq!(pose["title"], "foxglove.PoseInFrame");
        let position = &pose["properties"]["pose"]["properties"]["position"]["properties"];
        assert_eq!(position["x"]["type"], "number", "{pose:#}");
        assert_eq!(pose["properties"]["frame_id"]["type"], "string", "{pose:#}");
        let log = Topic::Events.schema().expect("a schema");
        assert_eq!(log.name, "foxglove.Log");
        let log: serde_json::Value = serde_json::from_slice(&log.json).expect("JSON");
        assert_eq!(log["title"], "foxglove.Log");
        assert_eq!(log["properties"]["message"]["type"], "string", "{log:#}");
        assert_eq!(
            log["properties"]["timestamp"]["properties"]["nsec"]["type"], "integer",
            "{log:#}"
        );
        assert!(Topic::TruthState.schema().is_none());
    }
}
