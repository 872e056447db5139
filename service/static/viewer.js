// The grasp viewer: builds the multipart request of POST /v1/grasp from the form and draws the answer (overlay,
// Q map, grasp table, timing, or the service's error). No framework, no build step, no storage: the API key lives
// in its input only, so it is gone with the tab.
"use strict";

const $ = (id) => document.getElementById(id);
const INTRINSICS = ["fx", "fy", "cx", "cy", "width", "height"];
const COLUMNS = [  // grasp table after rank, quality, valid and reason: [field of a grasp, header, decimals]
  ["pixel.u", "u px", 1], ["pixel.v", "v px", 1], ["pixel.angle", "angle rad", 3], ["pixel.width_px", "width px", 1],
  ["camera.x", "x", 3], ["camera.y", "y", 3], ["camera.z", "z", 3],
  ["robot.x", "x", 3], ["robot.y", "y", 3], ["robot.z", "z", 3], ["robot.yaw", "yaw rad", 3],
  ["robot.width_m", "width m", 3],
];
// What each reason of an invalid grasp means (the API's `reason`), shown when the pointer rests on it.
const REASONS = {
  no_support: "no surface found under the scene to stand objects on",
  no_object: "bare table, floor, padding or a wall under the centre: nothing to grasp",
  edge: "the chord or a finger runs into the view's edge, the frame's edge or missing depth",
  collision: "a finger, opened and lowered, would land on other relief (a neighbour, a wall, a taller part of the object)",
  no_depth: "no depth reading near the centre",
  too_wide: "wider than the gripper opens",
  outside_roi: "outside the requested roi",
  outside_workspace: "outside the requested workspace",
  below_table: "not above table_z",
};
// A few stops of matplotlib's inferno, for the Q map (dark: no grasp, bright: best).
const INFERNO = [[0, 0, 4], [87, 16, 110], [188, 55, 84], [249, 142, 9], [252, 255, 164]];

// ---- camera

function presetValues(option) {
  const [fx, fy, cx, cy, width, height] = option.dataset.k.split(" ").map(Number);
  return {fx, fy, cx, cy, width, height};
}

function setIntrinsics(k) {
  for (const name of INTRINSICS) $(name).value = k[name] ?? "";
  syncPreset();
}

// Show the preset the typed values match, or "custom".
function syncPreset() {
  const typed = INTRINSICS.map((name) => $(name).value === "" ? "" : Number($(name).value)).join(" ");
  const match = [...$("preset").options].find(
    (option) => option.dataset.k && Object.values(presetValues(option)).join(" ") === typed);
  $("preset").value = match ? match.value : "custom";
}

// A value after `key:` in YAML as ROS prints it: a scalar, an inline list `[a, b]` or a block list of `- a` lines.
function yamlValue(lines, key) {
  const at = lines.findIndex((line) => new RegExp(`^\\s*${key}\\s*:`).test(line));
  if (at < 0) return undefined;
  let rest = lines[at].slice(lines[at].indexOf(":") + 1).trim();
  if (rest.startsWith("[")) {
    for (let i = at + 1; !rest.includes("]") && i < lines.length; i++) rest += lines[i];
    return rest.replace(/[[\]]/g, "").split(",").map(Number);
  }
  if (rest !== "") return Number(rest);
  const items = [];
  for (let i = at + 1; i < lines.length && /^\s*-\s/.test(lines[i]); i++) items.push(Number(lines[i].trim().slice(1)));
  return items;
}

// sensor_msgs/CameraInfo as ROS 1 or 2 echo it (K or k), a camera calibration file (camera_matrix.data), or JSON.
function parseCameraInfo(text) {
  let info;
  try {
    const json = JSON.parse(text);
    info = {K: json.K ?? json.k ?? json.camera_matrix?.data, width: json.width ?? json.image_width,
            height: json.height ?? json.image_height};
  } catch {
    const lines = text.split(/\r?\n/);
    const matrix = lines.findIndex((line) => /^\s*camera_matrix\s*:/.test(line));
    info = {K: matrix >= 0 ? yamlValue(lines.slice(matrix + 1), "data") : yamlValue(lines, "[Kk]"),
            width: yamlValue(lines, "(image_)?width"), height: yamlValue(lines, "(image_)?height")};
  }
  if (!Array.isArray(info.K) || info.K.length !== 9 || info.K.some(Number.isNaN)) {
    throw new Error("no 3×3 K (9 numbers) found in the pasted CameraInfo");
  }
  const positive = (n) => (n > 0 ? n : undefined);  // ROS leaves 0 for unknown sizes
  return {fx: info.K[0], fy: info.K[4], cx: info.K[2], cy: info.K[5],
          width: positive(info.width), height: positive(info.height)};
}

// ---- files

function setFile(input, file) {
  const files = new DataTransfer();
  files.items.add(file);
  $(input).files = files.files;
}

// Which input a dropped file belongs to, from its first bytes: JPEG and 8-bit colour PNG are RGB, the rest depth.
async function imageKind(file) {
  const head = new Uint8Array(await file.slice(0, 26).arrayBuffer());
  const jpeg = head[0] === 0xff && head[1] === 0xd8;
  const png = String.fromCharCode(...head.slice(1, 4)) === "PNG";
  return jpeg || (png && head[24] === 8 && (head[25] === 2 || head[25] === 6)) ? "rgb" : "depth";
}

async function dropped(event) {
  event.preventDefault();
  $("drop").classList.remove("over");
  for (const file of event.dataTransfer.files) setFile(await imageKind(file), file);
}

async function fetchFile(url) {
  const response = await fetch(url);
  if (!response.ok) throw new Error(`${url}: ${response.status}`);
  return new File([await response.blob()], url.split("/").pop(), {type: response.headers.get("content-type")});
}

// Fill the form with the shipped sample frame and its camera, then post it.
async function trySample() {
  try {
    const [camera, depth, rgb] = await Promise.all([
      fetch("/ui/sample/camera.json").then((r) => r.json()), fetchFile("/ui/sample/depth.png"),
      fetchFile("/ui/sample/rgb.png")]);
    setFile("depth", depth);
    setFile("rgb", rgb);
    $("depth-scale").value = camera.depth_scale;
    setIntrinsics(camera.intrinsics);
    $("extrinsics").value = "[" + camera.extrinsics.map((row) => `[${row.join(", ")}]`).join(",\n ") + "]";
  } catch (error) {
    return showProblem(`the sample could not be loaded: ${error.message}`);
  }
  $("request").requestSubmit();
}

// ---- the request

function number(id) {
  const text = $(id).value.trim();
  return text === "" ? undefined : Number(text);
}

// The multipart `request` part: the JSON request without the images (depth_scale at the top level).
function requestMeta() {
  const intrinsics = Object.fromEntries(INTRINSICS.map((name) => [name, number(name)]));
  const extrinsicsText = $("extrinsics").value.trim();
  let extrinsics;
  try {
    extrinsics = extrinsicsText === "" ? undefined : JSON.parse(extrinsicsText);
  } catch (error) {
    throw new Error(`extrinsics are not JSON: ${error.message}`);
  }
  const options = {top_k: number("top-k"), mode: $("mode").value || undefined, model: $("model").value || undefined,
                   return_maps: true, return_overlay: true};
  return {depth_scale: number("depth-scale"), intrinsics, extrinsics, options};
}

function authHeaders() {
  const key = $("api-key").value;
  return key ? {"X-API-Key": key} : {};
}

async function submit(event) {
  event.preventDefault();
  clearAnswer();
  const depth = $("depth").files[0];
  if (!depth) return showProblem("choose a depth image first (or try the sample)");
  const form = new FormData();
  try {
    form.append("request", JSON.stringify(requestMeta()));
  } catch (error) {
    return showProblem(error.message);
  }
  form.append("depth", depth);
  if ($("rgb").files[0]) form.append("rgb", $("rgb").files[0]);
  $("status").textContent = "Posting…";
  $("submit").disabled = true;
  try {
    const response = await fetch("/v1/grasp", {method: "POST", body: form, headers: authHeaders()});
    const text = await response.text();
    if (response.ok) await render(JSON.parse(text));
    else showRefusal(response.status, text);
  } catch (error) {
    showProblem(`no answer from the service: ${error.message}`);
  } finally {
    $("submit").disabled = false;
  }
}

// ---- the answer

// A new request hides the last answer, so a refusal is never shown beside the grasps of another frame.
function clearAnswer() {
  for (const id of ["error", "picture", "grasps", "timing"]) $(id).hidden = true;
}

function showProblem(message) {
  $("status").textContent = "Not sent.";
  $("error-message").textContent = message;
  $("error-body").textContent = "";
  $("error").hidden = false;
}

// The service's own error body, as it sent it: status, code, message, field.
function showRefusal(status, text) {
  let error;
  try {
    error = JSON.parse(text).error;
  } catch {
    error = undefined;
  }
  $("status").textContent = `Refused: HTTP ${status}.`;
  $("error-message").textContent = error
    ? `${status} ${error.code}: ${error.message}${error.field ? ` (field: ${error.field})` : ""}` : `${status}`;
  $("error-body").textContent = text;
  $("error").hidden = false;
}

async function render(result) {
  $("overlay").src = "data:image/png;base64," + result.overlay;
  await $("overlay").decode();
  await drawQ(result.maps);
  $("picture").hidden = false;
  fillGrasps(result.grasps, result.frame);
  fillTiming(result.timing_ms);
  const m = result.model;
  $("status").textContent = `${result.grasps.length} grasp(s) from ${m.name} (${m.mode}) in `
    + `${result.timing_ms.total.toFixed(1)} ms.`;
}

function loadImage(src) {
  return new Promise((resolve, reject) => {
    const image = new Image();
    image.onload = () => resolve(image);
    image.onerror = () => reject(new Error("the image did not decode"));
    image.src = src;
  });
}

function inferno(t) {
  const x = Math.min(Math.max(t, 0), 1) * (INFERNO.length - 1);
  const i = Math.min(Math.floor(x), INFERNO.length - 2);
  return INFERNO[i].map((c, k) => c + (INFERNO[i + 1][k] - c) * (x - i));
}

// The Q map is a 16-bit PNG of the model's crop (value = offset + stored * scale); the canvas sees its top 8 bits,
// plenty for a picture. Colour and opacity grow with Q, so the frame shows through where there is no grasp.
async function drawQ(maps) {
  const image = await loadImage("data:image/png;base64," + maps.q.data);
  const {x0, y0, size, out_size, out_width: cols, out_height: rows} = maps.crop;
  const scratch = document.createElement("canvas");
  scratch.width = cols;
  scratch.height = rows;
  const context = scratch.getContext("2d", {willReadFrequently: true});
  context.drawImage(image, 0, 0);
  const pixels = context.getImageData(0, 0, cols, rows);
  for (let i = 0; i < pixels.data.length; i += 4) {
    const q = maps.q.offset + pixels.data[i] * 257 * maps.q.scale;
    pixels.data.set([...inferno(q), 230 * Math.sqrt(Math.min(Math.max(q, 0), 1))], i);
  }
  context.putImageData(pixels, 0, 0);
  const heat = $("heat");
  heat.width = $("overlay").naturalWidth;
  heat.height = $("overlay").naturalHeight;
  const out = heat.getContext("2d");
  const [width, height] = [cols * size / out_size, rows * size / out_size];  // one scale on both axes
  out.drawImage(scratch, x0, y0, width, height);
  out.strokeStyle = "#fff";
  out.setLineDash([6, 4]);
  out.strokeRect(x0 + 0.5, y0 + 0.5, width - 1, height - 1);
}

function cell(row, text, field) {
  const td = row.insertCell();
  td.textContent = text;
  if (field) td.dataset.field = field;
}

function fillGrasps(grasps, frame) {
  const table = $("grasps");
  table.replaceChildren();
  const groups = table.createTHead().insertRow();
  for (const [label, span] of [["", 4], ["pixel", 4], ["camera, m", 3], [`robot (${frame} frame), m`, 5]]) {
    const th = document.createElement("th");
    th.textContent = label;
    th.colSpan = span;
    groups.append(th);
  }
  const head = table.tHead.insertRow();
  for (const label of ["#", "quality", "valid", "reason", ...COLUMNS.map((c) => c[1])]) {
    const th = document.createElement("th");
    th.textContent = label;
    head.append(th);
  }
  const body = table.createTBody();
  grasps.forEach((grasp, i) => {
    const row = body.insertRow();
    row.className = grasp.valid ? "valid" : "invalid";
    cell(row, String(i + 1), "rank");
    cell(row, grasp.quality.toFixed(3), "quality");
    cell(row, grasp.valid ? "yes" : "no", "valid");
    cell(row, grasp.reason ?? "", "reason");
    if (grasp.reason) row.lastChild.title = REASONS[grasp.reason] ?? grasp.reason;
    for (const [field, , digits] of COLUMNS) {
      const value = field.split(".").reduce((part, key) => part[key], grasp);
      cell(row, value.toFixed(digits), field);
    }
  });
  table.hidden = false;
}

function fillTiming(timing) {
  const table = $("timing");
  table.replaceChildren();
  table.createCaption().textContent = "timing per stage, ms";
  const stages = table.createTHead().insertRow();
  const values = table.createTBody().insertRow();
  for (const [stage, ms] of Object.entries(timing)) {
    const th = document.createElement("th");
    th.textContent = stage;
    stages.append(th);
    cell(values, ms.toFixed(1), stage);
  }
  table.hidden = false;
}

// ---- models (listed when the key, if any, is right)

async function listModels() {
  const select = $("model");
  select.length = 1;
  $("models-note").textContent = "";
  let response;
  try {
    response = await fetch("/v1/models", {headers: authHeaders()});
  } catch {
    return;
  }
  if (!response.ok) {
    $("models-note").textContent = response.status === 401 ? "enter the API key to list the models" : "";
    return;
  }
  for (const model of (await response.json()).models) select.add(new Option(`${model.name} (${model.mode})`, model.name));
}

function start() {
  $("preset").addEventListener("change", () => {
    const option = $("preset").selectedOptions[0];
    if (option.dataset.k) setIntrinsics(presetValues(option));
  });
  for (const name of INTRINSICS) $(name).addEventListener("input", syncPreset);
  $("use-camera-info").addEventListener("click", () => {
    try {
      setIntrinsics(parseCameraInfo($("camera-info").value));
      $("error").hidden = true;
    } catch (error) {
      showProblem(error.message);
    }
  });
  const drop = $("drop");
  drop.addEventListener("dragover", (event) => {
    event.preventDefault();
    drop.classList.add("over");
  });
  drop.addEventListener("dragleave", () => drop.classList.remove("over"));
  drop.addEventListener("drop", dropped);
  $("sample").addEventListener("click", trySample);
  $("request").addEventListener("submit", submit);
  $("show-q").addEventListener("change", () => { $("heat").hidden = !$("show-q").checked; });
  $("api-key").addEventListener("change", listModels);
  setIntrinsics(presetValues($("preset").options[0]));
  listModels();
}

start();
