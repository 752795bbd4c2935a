//! The parameter protocol toward ground stations: PARAM_REQUEST_LIST (every parameter, in index order),
//! PARAM_REQUEST_READ (by name, or by index when `param_index` ≥ 0) and PARAM_SET (applied at once and
//! echoed with PARAM_VALUE; a refused value is answered with the value in force and a STATUSTEXT reason).
//! Unknown names are not answered, as PX4 does not. See [`crate::params`] for the table.

use mavlink::dialects::common::{
    MavMessage, MavSeverity, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA, PARAM_VALUE_DATA,
};

use super::{Firmware, Route};
use crate::params::{self, PARAMS, Settings};

impl Firmware {
    /// PARAM_VALUE of the parameter at `index`.
    fn param_value(&self, index: usize) -> MavMessage {
        let param = &PARAMS[index];
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: param.kind.encode(param.get(&self.settings)),
            param_count: PARAMS.len() as u16,
            param_index: index as u16,
            param_id: param.name.into(),
            param_type: param.kind.mav(),
        })
    }

    /// PARAM_REQUEST_LIST: every parameter, in index order.
    pub(super) fn on_param_request_list(&mut self, origin: Route) {
        for index in 0..PARAMS.len() {
            let value = self.param_value(index);
            self.send(origin, value);
        }
    }

    /// PARAM_REQUEST_READ: by index when `param_index` ≥ 0, else by name.
    pub(super) fn on_param_request_read(&mut self, origin: Route, data: &PARAM_REQUEST_READ_DATA) {
        let index = match usize::try_from(data.param_index) {
            Ok(index) => (index < PARAMS.len()).then_some(index),
            Err(_) => {
                params::find(data.param_id.to_str().unwrap_or_default()).map(|(index, _)| index)
            }
        };
        match index {
            Some(index) => {
                let value = self.param_value(index);
                self.send(origin, value);
            }
            None => tracing::debug!(?data, "PARAM_REQUEST_READ of an unknown parameter"),
        }
    }

    /// PARAM_SET: the value applied live when its type and range are right, echoed with PARAM_VALUE either
    /// way (the value in force), a refusal explained in a STATUSTEXT.
    pub(super) fn on_param_set(&mut self, origin: Route, data: &PARAM_SET_DATA) {
        let name = data.param_id.to_str().unwrap_or_default();
        let Some((index, param)) = params::find(name) else {
            tracing::debug!(%name, "PARAM_SET of an unknown parameter");
            return;
        };
        let outcome = if data.param_type != param.kind.mav() {
            Err(format!(
                "{name}: type {:?}, is {:?}",
                data.param_type,
                param.kind.mav()
            ))
        } else {
            param.with(&self.settings, param.kind.decode(data.param_value))
        };
        match outcome {
            Ok(settings) => self.set_settings(settings),
            Err(reason) => self.say(
                origin,
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("param refused: {reason}"),
            ),
        }
        let value = self.param_value(index);
        self.send(origin, value);
    }

    /// The tunable settings in force.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Counts every change of the settings (a runner saves the parameter file when it moves).
    pub fn settings_revision(&self) -> u64 {
        self.settings_revision
    }

    /// Puts new settings in force at once: gains into the flying cascade (its integrators kept), the
    /// commander's and the battery's values from the next cycle.
    pub fn set_settings(&mut self, settings: Settings) {
        if settings.gains != self.settings.gains {
            self.cascade.set_gains(&settings.gains);
        }
        self.settings = settings;
        self.settings_revision += 1;
    }
}
