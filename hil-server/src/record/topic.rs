//! The recording's channels: the topics of the server's own records ([`Topic`], each with its schema) and
//! the topics of the links' frames ([`link_topic`], [`decoded_topic`]).

use foxglove::{Encode, Schema, messages};
use schemars::{JsonSchema, SchemaGenerator, generate::SchemaSettings};

use super::format::{
    BaroJson, CameraJson, GpsJson, ImuJson, MagJson, MotorJson, RangeJson, SimControlJson,
    TruthState,
};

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
    /// `/tf`: the frame tree `world` → `ned` → `base_link` → `rotor_N` (foxglove.FrameTransforms).
    Transforms,
    /// `/scene`: the airframe, its thrust, the ground target, the trail and the hand's hold
    /// (foxglove.SceneUpdate).
    Scene,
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
    pub const ALL: [Topic; 14] = [
        Topic::Truth,
        Topic::TruthState,
        Topic::Target,
        Topic::Transforms,
        Topic::Scene,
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
            Topic::Transforms => "/tf",
            Topic::Scene => "/scene",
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

    /// The schema of its channel and the encoding of its messages: Foxglove's well-known schemas as the
    /// SDK gives them (protobuf) where one fits, else JSON under a JSON Schema derived from the record type.
    pub(super) fn schema(self) -> (Schema, &'static str) {
        match self {
            Topic::Truth | Topic::Target => protobuf::<messages::PoseInFrame>(),
            Topic::Transforms => protobuf::<messages::FrameTransforms>(),
            Topic::Scene => protobuf::<messages::SceneUpdate>(),
            Topic::Events => protobuf::<messages::Log>(),
            Topic::TruthState => json::<TruthState>(),
            Topic::Imu => json::<ImuJson>(),
            Topic::Mag => json::<MagJson>(),
            Topic::Baro => json::<BaroJson>(),
            Topic::Range => json::<RangeJson>(),
            Topic::Camera => json::<CameraJson>(),
            Topic::Gps => json::<GpsJson>(),
            Topic::Motors => json::<MotorJson<'static>>(),
            Topic::SimControl => json::<SimControlJson<'static>>(),
        }
    }
}

/// The SDK's schema of a well-known Foxglove message, and `protobuf`.
fn protobuf<T: Encode>() -> (Schema, &'static str) {
    let schema = T::get_schema().expect("the SDK's well-known messages have schemas");
    (schema, "protobuf")
}

/// The JSON Schema of `T` (subschemas inline, as a single document) under `T`'s schema name, and `json`.
fn json<T: JsonSchema>() -> (Schema, &'static str) {
    let generator =
        SchemaGenerator::new(SchemaSettings::draft07().with(|s| s.inline_subschemas = true));
    let schema = generator.into_root_schema_for::<T>();
    let data = serde_json::to_vec(&schema).expect("a JSON Schema serialises");
    (
        Schema::new(T::schema_name().into_owned(), "jsonschema", data),
        "json",
    )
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
    fn the_well_known_topics_carry_foxgloves_schemas_and_the_rest_derived_json_schemas() {
        let (pose, encoding) = Topic::Truth.schema();
        assert_eq!(
            (pose.name.as_str(), pose.encoding.as_str(), encoding),
            ("foxglove.PoseInFrame", "protobuf", "protobuf")
        );
        assert_eq!(
            Topic::Transforms.schema().0.name,
            "foxglove.FrameTransforms"
        );
        assert_eq!(Topic::Scene.schema().0.name, "foxglove.SceneUpdate");
        assert_eq!(Topic::Events.schema().0.name, "foxglove.Log");
        let (motors, encoding) = Topic::Motors.schema();
        assert_eq!((motors.encoding.as_str(), encoding), ("jsonschema", "json"));
        let motors: serde_json::Value = serde_json::from_slice(&motors.data).expect("JSON");
        assert_eq!(motors["title"], "hil_bench.MotorRecord");
        assert_eq!(
            motors["properties"]["verdict_code"]["type"], "integer",
            "{motors:#}"
        );
        let state: serde_json::Value =
            serde_json::from_slice(&Topic::TruthState.schema().0.data).expect("JSON");
        assert_eq!(
            state["properties"]["rotor_speed_rad_s"]["type"], "array",
            "{state:#}"
        );
    }

    /// The layout the repository ships opens on the 3D view and plots fields the channels have.
    #[test]
    fn the_foxglove_layout_shows_the_scene_and_plots_fields_of_the_recording() {
        let layout: serde_json::Value =
            serde_json::from_str(include_str!("../../../docs/foxglove-layout.json")).expect("JSON");
        let panels = layout["configById"].as_object().expect("panels");
        let scene = &panels["3D!hilscene"];
        assert_eq!(scene["followTf"], crate::scene::BODY_FRAME);
        assert_eq!(
            scene["layers"]["hilgrid"]["frameId"],
            crate::scene::WORLD_FRAME
        );
        assert_eq!(scene["topics"]["/scene"]["visible"], true);
        assert_eq!(layout["layout"]["first"], "3D!hilscene");
        let mut plotted = 0;
        for (id, panel) in panels.iter().filter(|(id, _)| id.starts_with("Plot!")) {
            for path in panel["paths"].as_array().expect("paths") {
                let value = path["value"].as_str().expect("a message path");
                let (name, field) = value.split_once('.').expect("topic.field");
                let field = field.split('[').next().expect("a field");
                let topic = Topic::ALL.into_iter().find(|t| t.name() == name);
                let topic = topic.unwrap_or_else(|| panic!("{id}: {name} is no channel"));
                let schema: serde_json::Value =
                    serde_json::from_slice(&topic.schema().0.data).expect("a JSON schema");
                assert!(schema["properties"][field].is_object(), "{id}: {value}");
                plotted += 1;
            }
        }
        assert_eq!(plotted, 7, "roll, pitch, yaw and four motors");
    }
}
