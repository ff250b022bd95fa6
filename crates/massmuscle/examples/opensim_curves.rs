//! Evaluates OpenSim's muscle curves as massmuscle implements them
//! (`massmuscle::model::opensim`), for the comparison against OpenSim
//! itself (reference/test_opensim_curves.py). An example binary rather than
//! a CLI subcommand: it adds nothing to the user-facing command.
//!
//! Reads a JSON list of requests on stdin,
//! `[{"law": "millard2012", "curve": "tendon-force-length",
//!    "params": {"strain_at_one_norm_force": 0.06}, "x": [1.0, 1.01]}]`,
//! and writes one JSON object per request, in order, as a list:
//! `{"domain": [lo, hi], "value": [...], "slope": [...],
//!   "integral": [...] | null}` (normalised units as OpenSim's; velocities
//! negative when shortening). Exit status 2 with a message on bad input.
//!
//! Run: `cargo run --release -p massmuscle --example opensim_curves < requests.json`

use massmuscle::model::opensim::build;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::io::Read;
use std::process::ExitCode;

fn answer(request: &Value, index: usize) -> Result<Value, String> {
    let field = |name: &str| {
        request
            .get(name)
            .ok_or_else(|| format!("request {index}: missing `{name}`"))
    };
    let text = |name: &str| {
        field(name)?
            .as_str()
            .map(str::to_string)
            .ok_or_else(|| format!("request {index}: `{name}` must be a string"))
    };
    let law = text("law")?;
    let curve = text("curve")?;
    let mut params = BTreeMap::new();
    if let Some(p) = request.get("params") {
        let p = p
            .as_object()
            .ok_or_else(|| format!("request {index}: `params` must be an object"))?;
        for (k, v) in p {
            let v = v
                .as_f64()
                .ok_or_else(|| format!("request {index}: params.{k} must be a number, got {v}"))?;
            params.insert(k.clone(), v);
        }
    }
    let xs = field("x")?
        .as_array()
        .ok_or_else(|| format!("request {index}: `x` must be a list of numbers"))?
        .iter()
        .map(|v| {
            v.as_f64()
                .ok_or_else(|| format!("request {index}: `x` holds {v}, not a number"))
        })
        .collect::<Result<Vec<f64>, String>>()?;
    let c = build(&law, &curve, params).map_err(|e| format!("request {index}: {e}"))?;
    let (lo, hi) = c.domain();
    let (mut value, mut slope, mut integral) = (Vec::new(), Vec::new(), Vec::new());
    for &x in &xs {
        let (y, dy) = c.eval(x);
        value.push(y);
        slope.push(dy);
        if let Some(i) = c.integral(x) {
            integral.push(i);
        }
    }
    let all_finite = value
        .iter()
        .chain(&slope)
        .chain(&integral)
        .all(|v| v.is_finite());
    if !all_finite {
        return Err(format!(
            "request {index}: {law} {curve} is not finite at some x"
        ));
    }
    let integral = if integral.is_empty() && !xs.is_empty() {
        Value::Null
    } else {
        json!(integral)
    };
    Ok(json!({"domain": [lo, hi], "value": value, "slope": slope, "integral": integral}))
}

fn main() -> ExitCode {
    let mut input = String::new();
    if let Err(e) = std::io::stdin().read_to_string(&mut input) {
        eprintln!("opensim_curves: cannot read stdin: {e}");
        return ExitCode::from(2);
    }
    let requests: Vec<Value> = match serde_json::from_str(&input) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("opensim_curves: stdin is not a JSON list of requests: {e}");
            return ExitCode::from(2);
        }
    };
    let mut out = Vec::new();
    for (i, r) in requests.iter().enumerate() {
        match answer(r, i) {
            Ok(v) => out.push(v),
            Err(e) => {
                eprintln!("opensim_curves: {e}");
                return ExitCode::from(2);
            }
        }
    }
    println!("{}", Value::Array(out));
    ExitCode::SUCCESS
}
