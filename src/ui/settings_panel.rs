//! The settings page: the station file and its devices (simulated or real,
//! with ports and protocols), applied by restarting the station; and the
//! window's own settings (theme, overlays — kept by eframe).

use super::context::ViewerContext;
use crate::config::{DeviceKind, DevicesConfig, StationConfig};
use crate::devices::protocol::RangeProtocol;
use crate::engine::Command;

/// What the page asks the app to do.
#[derive(Debug, Clone, PartialEq)]
pub enum SettingsAction {
    /// Restart the station with this configuration.
    Apply(Box<StationConfig>),
}

/// The page's editing state.
#[derive(Debug, Default)]
pub struct SettingsPanel {
    /// The configuration being edited (a copy; the engine keeps its own).
    pub draft: Option<StationConfig>,
    /// Where to save the station file.
    pub save_path: String,
    pub message: Option<String>,
}

/// A row: the role's name and a choice of device kind.
fn kind_picker(ui: &mut egui::Ui, role: &str, kind: &mut DeviceKind, choices: &[DeviceKind]) {
    let name = ui.label(role);
    egui::ComboBox::from_id_salt(role)
        .selected_text(format!("{kind:?}").to_lowercase())
        .show_ui(ui, |ui| {
            for c in choices {
                ui.selectable_value(kind, *c, format!("{c:?}").to_lowercase());
            }
        })
        .response
        .labelled_by(name.id);
}

fn path_field(ui: &mut egui::Ui, label: &str, value: &mut Option<std::path::PathBuf>) {
    let mut text = value
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_default();
    let name = ui.label(label);
    if ui
        .text_edit_singleline(&mut text)
        .labelled_by(name.id)
        .changed()
    {
        *value = (!text.trim().is_empty()).then(|| text.trim().into());
    }
}

/// The plant link, folded away: a Modbus switch with its address and write
/// permission, the MQTT broker URL (empty: off).
fn plant_rows(ui: &mut egui::Ui, draft: &mut StationConfig) {
    egui::CollapsingHeader::new("Plant link").show(ui, |ui| {
        ui.label("No listener unless switched on; bind 127.0.0.1 or the cell's network.");
        egui::Grid::new("plant_settings")
            .num_columns(2)
            .show(ui, |ui| plant_grid(ui, draft));
    });
    // Nothing set: no sections in the saved file.
    if draft
        .plc
        .as_ref()
        .is_some_and(|p| p.modbus.is_none() && !p.modbus_write)
    {
        draft.plc = None;
    }
    if draft
        .plant
        .as_ref()
        .is_some_and(|p| *p == Default::default())
    {
        draft.plant = None;
    }
}

fn plant_grid(ui: &mut egui::Ui, draft: &mut StationConfig) {
    let plc = draft.plc.get_or_insert_with(Default::default);
    let mut on = plc.modbus.is_some();
    ui.label("PLC");
    if ui.checkbox(&mut on, "Modbus TCP server").changed() {
        plc.modbus = on.then(|| "127.0.0.1:1502".to_owned());
    }
    ui.end_row();
    if let Some(addr) = plc.modbus.as_mut() {
        let name = ui.label("Modbus address (ADDR:PORT)");
        ui.text_edit_singleline(addr).labelled_by(name.id);
        ui.end_row();
        let name = ui.label("Modbus writes");
        ui.checkbox(&mut plc.modbus_write, "holding registers writable")
            .labelled_by(name.id);
        ui.end_row();
    }
    let plant = draft.plant.get_or_insert_with(Default::default);
    let mut url = plant.mqtt.clone().unwrap_or_default();
    let name = ui.label("MQTT (mqtt://HOST:PORT/PREFIX)");
    if ui
        .text_edit_singleline(&mut url)
        .labelled_by(name.id)
        .changed()
    {
        plant.mqtt = (!url.trim().is_empty()).then(|| url.trim().to_owned());
    }
    ui.end_row();
}

/// The devices per role: kind, then the port, source or protocol it needs.
fn device_grid(ui: &mut egui::Ui, d: &mut DevicesConfig) {
    egui::Grid::new("device_settings")
        .num_columns(2)
        .show(ui, |ui| {
            kind_picker(
                ui,
                "Camera",
                &mut d.camera,
                &[DeviceKind::Sim, DeviceKind::Opencv],
            );
            ui.end_row();
            if d.camera == DeviceKind::Opencv {
                let mut src = d.camera_source.clone().unwrap_or_default();
                let name = ui.label("Camera source (0, /dev/video2, file, URL)");
                if ui
                    .text_edit_singleline(&mut src)
                    .labelled_by(name.id)
                    .changed()
                {
                    d.camera_source = (!src.trim().is_empty()).then(|| src.trim().to_owned());
                }
                ui.end_row();
            }
            kind_picker(
                ui,
                "Galvo",
                &mut d.galvo,
                &[DeviceKind::Sim, DeviceKind::Serial],
            );
            ui.end_row();
            if d.galvo == DeviceKind::Serial {
                path_field(ui, "Galvo bridge port", &mut d.galvo_port);
                ui.end_row();
            }
            kind_picker(
                ui,
                "Rangefinder",
                &mut d.rangefinder,
                &[DeviceKind::Sim, DeviceKind::Serial],
            );
            ui.end_row();
            if d.rangefinder == DeviceKind::Serial {
                path_field(ui, "Rangefinder port", &mut d.rangefinder_port);
                ui.end_row();
                let name = ui.label("Protocol");
                let p = d.rangefinder_protocol.get_or_insert(RangeProtocol::Jrt);
                egui::ComboBox::from_id_salt("range_protocol")
                    .selected_text(p.name())
                    .show_ui(ui, |ui| {
                        for c in [
                            RangeProtocol::Benewake,
                            RangeProtocol::Jrt,
                            RangeProtocol::Ascii,
                        ] {
                            ui.selectable_value(p, c, c.name());
                        }
                    })
                    .response
                    .labelled_by(name.id);
                ui.end_row();
            }
        });
}

impl SettingsPanel {
    /// Draws the page for the station in force (`current`); Apply sends
    /// [`Command::Restart`] (the engine reopens the station) and returns
    /// what was applied.
    pub fn show(
        &mut self,
        ui: &mut egui::Ui,
        ctx: &ViewerContext<'_>,
        current: Option<&StationConfig>,
    ) -> Option<SettingsAction> {
        let action = self.draw(ui, current);
        if let Some(SettingsAction::Apply(c)) = &action {
            ctx.send(Command::Restart(c.clone()));
        }
        action
    }

    fn draw(
        &mut self,
        ui: &mut egui::Ui,
        current: Option<&StationConfig>,
    ) -> Option<SettingsAction> {
        if self.draft.is_none() {
            self.draft = current.cloned();
        }
        let Some(draft) = self.draft.as_mut() else {
            ui.label("No station is configured.");
            return None;
        };
        let mut action = None;
        ui.heading(format!("Station: {}", draft.name));
        device_grid(ui, &mut draft.devices);
        plant_rows(ui, draft);
        let mut revert = false;
        ui.horizontal(|ui| {
            if ui.button("Apply (restart the station)").clicked() {
                action = Some(SettingsAction::Apply(Box::new(draft.clone())));
            }
            revert = ui.button("Revert").clicked();
        });
        if revert {
            self.draft = current.cloned();
        }
        ui.horizontal(|ui| {
            let name = ui.label("Save the station file as");
            ui.text_edit_singleline(&mut self.save_path)
                .labelled_by(name.id);
            if ui.button("Save").clicked() {
                self.message = Some(match self.draft.as_ref().map(save_station) {
                    Some(Ok(text)) => match crate::util::write_atomic(
                        std::path::Path::new(&self.save_path),
                        text.as_bytes(),
                    ) {
                        Ok(()) => format!("saved {}", self.save_path),
                        Err(e) => format!(
                            "cannot write {}: {e}",
                            self.save_path,
                            e = crate::util::Chain(&e)
                        ),
                    },
                    Some(Err(e)) => crate::util::chain(&e),
                    None => "no station to save".into(),
                });
            }
        });
        if let Some(m) = &self.message {
            ui.label(m);
        }
        action
    }
}

/// The station settings could not be written as TOML.
#[derive(Debug, thiserror::Error)]
#[error("cannot write the station file")]
pub struct SaveStationError(#[from] toml::ser::Error);

/// The station file's text.
pub fn save_station(config: &StationConfig) -> Result<String, SaveStationError> {
    Ok(toml::to_string_pretty(config)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_saved_station_file_reads_back_the_same() {
        let c = StationConfig::default_sim().unwrap();
        let text = save_station(&c).unwrap();
        let back = StationConfig::parse(&text, std::path::Path::new("saved.toml")).unwrap();
        assert_eq!(back, c);
    }
}
