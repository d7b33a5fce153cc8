//! The Foxglove layout of a team's scene: the 3D panel (robots, drones, edges, the Δ-disk of one
//! robot and its estimate), λ_min(O_i) and estimation-error plots per robot (the paper's Figs. 6
//! and 7), the phase, and the log of faults and decisions. The recorder writes it beside each
//! recording (`RUN_DIR/resmon-layout.json`); `deploy/foxglove/resmon-layout.json` is the one of
//! the paper's team. Import it from the viewer's layout menu.

use crate::scene::{SceneTopic, robot_rgb};
use serde_json::{Value, json};

/// The layout's file name in a run directory.
pub const LAYOUT_FILE: &str = "resmon-layout.json";

fn hex([r, g, b]: [u8; 3]) -> String {
    format!("#{r:02x}{g:02x}{b:02x}")
}

fn plot(title: &str, field: &str, robots: usize) -> Value {
    let paths: Vec<Value> = (0..robots)
        .map(|i| {
            json!({
                "value": format!("{}.robots[{i}].{field}", SceneTopic::Metrics.topic()),
                "enabled": true,
                "timestampMethod": "logTime",
                "label": format!("robot {}", i + 1),
                "color": hex(robot_rgb(i)),
            })
        })
        .collect();
    json!({ "title": title, "paths": paths, "showLegend": true, "legendDisplay": "floating", "xAxisVal": "timestamp", "isSynced": true, "showXAxisLabels": true, "showYAxisLabels": true })
}

/// The layout for a team of `robots` robots whose Δ-disk and estimate of robot `selected`
/// (0-based) are shown; the other robots' are one click away in the 3D panel's topic list.
pub fn layout(robots: usize, selected: usize) -> Value {
    let mut topics = serde_json::Map::new();
    for t in [SceneTopic::Team, SceneTopic::Sensors, SceneTopic::Drones] {
        topics.insert(t.topic(), json!({ "visible": true }));
    }
    topics.insert(SceneTopic::Robots.topic(), json!({ "visible": false }));
    for i in 0..robots {
        topics.insert(SceneTopic::DeltaDisk(i).topic(), json!({ "visible": i == selected }));
        topics.insert(SceneTopic::Estimate(i).topic(), json!({ "visible": i == selected, "type": "arrow", "arrowScale": [0.06, 0.015, 0.015], "color": hex(robot_rgb(i)) }));
    }
    json!({
        "configById": {
            "3D!resmon-scene": {
                "followTf": crate::scene::WORLD_FRAME,
                "followMode": "follow-none",
                "cameraState": { "perspective": false, "distance": 4.5, "phi": 0.0, "thetaOffset": 0.0, "target": [0, 0, 0], "targetOffset": [0, 0, 0], "targetOrientation": [0, 0, 0, 1], "fovy": 45, "near": 0.01, "far": 100 },
                "scene": { "enableStats": false, "labelScaleFactor": 1 },
                "layers": { "grid": { "layerId": "foxglove.Grid", "visible": true, "size": 4, "divisions": 16, "color": "#c0c0c080", "position": [0, 0, 0] } },
                "transforms": {},
                "topics": topics,
            },
            "Plot!resmon-lambda": plot("λ_min(O_i) (Fig. 7)", "lambda_min", robots),
            "Plot!resmon-error": plot("estimation error, m (Fig. 6)", "error", robots),
            "StateTransitions!resmon-phase": { "paths": [{ "value": format!("{}.phase", SceneTopic::Metrics.topic()), "timestampMethod": "logTime", "label": "phase" }], "isSynced": true },
            "RosOut!resmon-events": { "searchTerms": [], "minLogLevel": 1, "topicToRender": SceneTopic::Events.topic() },
        },
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": { "speed": 1 },
        "layout": {
            "direction": "row",
            "first": "3D!resmon-scene",
            "second": {
                "direction": "column",
                "first": "Plot!resmon-lambda",
                "second": {
                    "direction": "column",
                    "first": "Plot!resmon-error",
                    "second": { "direction": "column", "first": "StateTransitions!resmon-phase", "second": "RosOut!resmon-events", "splitPercentage": 30 },
                    "splitPercentage": 45,
                },
                "splitPercentage": 35,
            },
            "splitPercentage": 55,
        },
    })
}

/// The channels a viewer showing [`layout`] subscribes to: the 3D panel's visible topics and the
/// transforms (`/tf`) that place them, and the topics the plots, the phase and the log read.
pub fn subscribed_topics(robots: usize, selected: usize) -> Vec<String> {
    let l = layout(robots, selected);
    let panels = &l["configById"];
    let mut topics = std::collections::BTreeSet::from([SceneTopic::Transforms.topic()]);
    if let Some(t) = panels["3D!resmon-scene"]["topics"].as_object() {
        topics.extend(t.iter().filter(|(_, c)| c["visible"] == true).map(|(k, _)| k.clone()));
    }
    for panel in panels.as_object().into_iter().flat_map(|p| p.values()) {
        // A message path is the topic, then the field (`/scene/metrics.robots[0].error`).
        let paths = panel["paths"].as_array().into_iter().flatten().filter_map(|p| p["value"].as_str());
        topics.extend(paths.chain(panel["topicToRender"].as_str()).filter_map(|p| p.split('.').next()).map(str::to_string));
    }
    topics.into_iter().collect()
}

/// The layout as the file holds it.
pub fn layout_text(robots: usize, selected: usize) -> String {
    serde_json::to_string_pretty(&layout(robots, selected)).expect("a JSON value serialises") + "\n"
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_panel_of_the_layout_is_placed_and_every_path_names_a_scene_channel() {
        let l = layout(3, 0);
        let ids: Vec<&String> = l["configById"].as_object().unwrap().keys().collect();
        let tree = l["layout"].to_string();
        for id in &ids {
            assert!(tree.contains(&format!("\"{id}\"")), "panel {id} is not in the layout tree");
        }
        let paths = l["configById"]["Plot!resmon-lambda"]["paths"].as_array().unwrap();
        assert_eq!(paths.len(), 3);
        assert_eq!(paths[2]["value"], "/scene/metrics.robots[2].lambda_min");
        let topics = l["configById"]["3D!resmon-scene"]["topics"].as_object().unwrap();
        assert_eq!(topics["/scene/robot_1/delta_disk"]["visible"], true);
        assert_eq!(topics["/scene/robot_2/delta_disk"]["visible"], false);
        assert_eq!(topics["/scene/sensors"]["visible"], true, "the pies are part of the team");
        let subscribed = subscribed_topics(3, 0);
        assert_eq!(subscribed, ["/scene/events", "/scene/metrics", "/scene/robot_1/delta_disk", "/scene/robot_1/estimate", "/scene/sensors", "/scene/team", "/scene/drones", "/tf"].map(String::from).into_iter().collect::<std::collections::BTreeSet<_>>().into_iter().collect::<Vec<_>>());
    }
}
