"""The loaded models: every NAME.onnx + NAME.json pair of one folder, checked, opened and warmed up.

A model is trusted only through its manifest: the sha256 must match the ONNX bytes and the session's input and
outputs must match the names, channels and size the manifest declares. Anything wrong is a `problem` (one log
line each); the app is ready only when there is at least one model and no problem, so a broken deployment
fails its readiness probe instead of quietly serving a fallback. Each model has a session using all cores (for a
lone request) and, on a multi-core CPU, a single-thread one (for concurrent requests); `Cores` picks per inference.

Who answers is decided once, after loading (`Registry.decide`): per mode, the float32 model or a variant that serves
in its place (`service.variants`, auto by the start-up timing or pinned by GRASP_VARIANT); per channel set, the
default for requests that name neither mode nor model (ranked, or pinned by GRASP_DEFAULT_FOR_RGB_DEPTH /
GRASP_DEFAULT_FOR_DEPTH). Each choice keeps its reason, which the start-up log, /v1/models and /metrics repeat.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import onnxruntime as ort

from service import selfcheck, variants
from service.cores import Cores
from service.errors import invalid
from service.manifest import Manifest, ManifestError, is_manifest
from service.settings import Settings, env_name

log = logging.getLogger("service.registry")

# Modes that can serve each channel set sent; on equal (or unrecorded) accuracy, more channels first.
PREFERENCE = {True: ("rgbd", "grey_depth", "depth"), False: ("depth",)}
CHANNEL_SETS = {True: "rgb+depth", False: "depth"}  # as /v1/models (`default_for`) and /metrics name them
DEFAULT_PINS = {True: "default_for_rgb_depth", False: "default_for_depth"}  # the setting pinning each default


def recorded_top1(evaluation: dict) -> float:
    """Top-1 on unseen objects as recorded (image-wise if that is all there is; a manifest exported with a single
    report holds it at the top level); -1 if none."""
    for report in (evaluation.get("object_wise"), evaluation.get("image_wise"), evaluation):
        value = (report or {}).get("top1_accuracy")
        if isinstance(value, int | float):
            return float(value)
    return -1.0


def held_out_accuracy(manifest: Manifest) -> float:
    """The manifest's held-out top-1; a variant's is its source's less the cost it measured (-1: unknown), never
    more than its source's: a variant that measured better did so by chance. The source's figure is the one measured
    beside the variant's (same images) where the variant's manifest records it."""
    evaluation = manifest.evaluation or {}
    if "source_evaluation" not in evaluation:
        return recorded_top1(evaluation)
    source = evaluation.get("source_top1_accuracy")
    if not isinstance(source, int | float):
        source = recorded_top1(evaluation["source_evaluation"] or {})
    cost = variants.cost_points(manifest)
    return float(source) - max(cost, 0.0) / 100 if source >= 0 and cost is not None else -1.0


def closed_loop_success(manifest: Manifest) -> float:
    """Success over every closed-loop trial the manifest records (`evaluation.closed_loop`); a variant without trials
    of its own takes its source's, so a mode ranks the same whether its int8 variant or its source serves; -1 if
    none."""
    evaluation = manifest.evaluation or {}
    record = evaluation.get("closed_loop") or (evaluation.get("source_evaluation") or {}).get("closed_loop") or {}
    value = record.get("success_rate")
    return float(value) if isinstance(value, int | float) else -1.0


def default_rank(manifest: Manifest) -> tuple[float, float]:
    """How a default model is chosen: by how it grasps in the closed loop where that is recorded, then by its
    offline accuracy on unseen objects."""
    return closed_loop_success(manifest), held_out_accuracy(manifest)


def describe_rank(manifest: Manifest) -> str:
    """The figures `default_rank` orders by, in words, for the reason a default gives."""
    success, top1 = default_rank(manifest)
    loop = f"closed-loop success {success:g} %" if success >= 0 else "no closed-loop trials"
    offline = f"held-out top-1 {top1:.3f}" if top1 >= 0 else "no held-out top-1"
    return f"{loop}, {offline}"


def takes_any_size(session: ort.InferenceSession) -> bool:
    """Whether a session's input has a free height or width: the service then feeds it the whole frame."""
    shape = session.get_inputs()[0].shape
    return len(shape) == 4 and not all(isinstance(d, int) for d in shape[2:])


@dataclass
class LoadedModel:
    manifest: Manifest
    sessions: dict[int, ort.InferenceSession]  # by intra-op threads: all cores, and 1 for concurrent requests
    onnx_path: Path
    cores: Cores
    speed: variants.Speed | None = None  # a variant's speed over its source's on this CPU, timed at start-up
    verdict: variants.Verdict | None = None  # a variant's: whether it serves its mode in place of its source, why

    @property
    def name(self) -> str:
        return self.manifest.name

    @property
    def kind(self) -> str:
        """float32 for a source, else the variant it is (int8, fp16), as GRASP_VARIANT names them."""
        return self.manifest.training.get("variant") or "float32"

    @property
    def preferred(self) -> bool:
        """A variant that serves its mode in place of its source here (see `service.variants`)."""
        return self.verdict is not None and self.verdict.serves

    @property
    def session(self) -> ort.InferenceSession:
        """The session a lone request runs on (all cores)."""
        return self.sessions[max(self.sessions)]

    @property
    def any_size(self) -> bool:
        """Whether the network takes inputs of any height and width (`model_export.graph.any_input_size`), so the
        service shows it the whole frame at the trained scale instead of one input_size square."""
        return takes_any_size(self.session)

    @property
    def provider(self) -> str:
        """The execution provider onnxruntime actually uses (it falls back to the CPU if CUDA cannot start)."""
        return self.session.get_providers()[0]

    def infer(self, batch: np.ndarray) -> dict[str, np.ndarray]:
        """[N, C, S, S] float32 -> {output name: [N, 1, S, S]}.

        Frames run one at a time: the session then only ever sees batch 1, so its memory arena stays at the
        size warm-up gave it (a single batch-8 call would grow a session's RSS from about 210 to 540 MiB for good),
        and on a CPU a batch is no faster than its frames in turn.
        """
        names = self.manifest.output_names
        with self.cores.claim() as threads:  # decoding and pre/postprocessing of other requests run around it
            session = self.sessions[threads]
            runs = [session.run(names, {self.manifest.input_name: batch[i : i + 1]}) for i in range(len(batch))]
        return {n: np.concatenate([r[k] for r in runs]) if len(runs) > 1 else runs[0][k] for k, n in enumerate(names)}


@functools.cache
def shared_cpu_arena() -> None:
    """One CPU memory arena for every session of the process, registered once. Each session would otherwise keep
    its own: two sessions per model (all cores, one thread) for seven models held 932 MiB after loading, 300 shared."""
    info = ort.OrtMemoryInfo("Cpu", ort.OrtAllocatorType.ORT_ARENA_ALLOCATOR, 0, ort.OrtMemType.DEFAULT)
    ort.create_and_register_allocator(info, ort.OrtArenaCfg(0, -1, -1, -1))


def session_options(settings: Settings, threads: int | None = None) -> ort.SessionOptions:
    """Explicit threads: ORT would otherwise size its pool to the host, oversubscribing a pinned container."""
    shared_cpu_arena()
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads or settings.intra_op_threads
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.add_session_config_entry("session.intra_op.allow_spinning", "1" if settings.allow_spinning else "0")
    options.add_session_config_entry("session.inter_op.allow_spinning", "0")
    options.add_session_config_entry("session.use_env_allocators", "1")
    return options


def check_signature(session: ort.InferenceSession, manifest: Manifest) -> None:
    inputs = session.get_inputs()
    if len(inputs) != 1 or inputs[0].name != manifest.input_name:
        raise ManifestError(f"model input {[i.name for i in inputs]} is not [{manifest.input_name!r}]")
    shape = inputs[0].shape
    expected = [manifest.n_channels, manifest.input_size, manifest.input_size]
    if len(shape) != 4 or any(isinstance(d, int) and d != e for d, e in zip(shape[1:], expected, strict=True)):
        raise ManifestError(f"model input shape {shape} does not fit [N, {', '.join(map(str, expected))}]")
    outputs = {o.name for o in session.get_outputs()}
    missing = [n for n in manifest.output_names if n not in outputs]
    if missing:
        raise ManifestError(f"model lacks outputs {missing}")


def providers(device: str) -> list[str]:
    """CUDA first when asked for or when this onnxruntime build has it (the onnxruntime-gpu extra), CPU always."""
    cuda = device == "cuda" or (device == "auto" and "CUDAExecutionProvider" in ort.get_available_providers())
    return ["CUDAExecutionProvider", "CPUExecutionProvider"] if cuda else ["CPUExecutionProvider"]


def open_session(onnx_path: Path, options: ort.SessionOptions, device: str) -> ort.InferenceSession:
    try:
        return ort.InferenceSession(str(onnx_path), options, providers=providers(device))
    except Exception as exc:  # onnxruntime raises its own untyped errors for unreadable graphs
        raise ManifestError(f"{onnx_path}: onnxruntime cannot open it: {exc}") from exc


def open_sessions(onnx_path: Path, settings: Settings) -> dict[int, ort.InferenceSession]:
    """Sessions by intra-op threads: all cores, plus one thread on a multi-core CPU; a GPU session serves both."""
    wide = open_session(onnx_path, session_options(settings), settings.device)
    if wide.get_providers()[0] != "CPUExecutionProvider":
        return dict.fromkeys({1, settings.intra_op_threads}, wide)
    sessions = {settings.intra_op_threads: wide}
    if settings.intra_op_threads > 1:
        sessions[1] = open_session(onnx_path, session_options(settings, 1), "cpu")
    return sessions


def load_model(manifest_path: Path, settings: Settings, cores: Cores) -> LoadedModel:
    manifest = Manifest.load(manifest_path)
    onnx_path = manifest.verify(manifest_path)
    sessions = open_sessions(onnx_path, settings)
    names = manifest.output_names
    blank = {manifest.input_name: np.zeros((1, manifest.n_channels, manifest.input_size, manifest.input_size),
                                           np.float32)}
    for session in set(sessions.values()):
        check_signature(session, manifest)
        for _ in range(settings.warmup_runs):
            session.run(names, blank)
    model = LoadedModel(manifest, sessions, onnx_path, cores)
    selfcheck.verify(manifest, manifest_path, lambda x: model.session.run(names, {manifest.input_name: x}))
    return model


@dataclass(frozen=True)
class Choice:
    """Which model answers (a mode, or the requests of a channel set that name neither mode nor model) and why:
    `basis` one word for metric labels (pinned, timing, accuracy, untimed, refused, ranked, only, none), `reason` a
    sentence for people."""

    model: LoadedModel | None
    basis: str
    reason: str


@dataclass
class Registry:
    models: dict[str, LoadedModel] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    cores: Cores = field(default_factory=lambda: Cores(1))
    refused: dict[str, str] = field(default_factory=dict)  # model name -> why it is not served (a failed check)
    refused_manifests: dict[str, Manifest] = field(default_factory=dict)  # their manifests, to say which mode lost one
    variant: str = "auto"  # GRASP_VARIANT as `decide` applied it
    modes: dict[str, Choice] = field(default_factory=dict)  # mode -> the model answering it
    defaults: dict[str, Choice] = field(default_factory=dict)  # channel set -> the model answering a bare request

    @classmethod
    def load(cls, model_dir: Path, settings: Settings) -> Registry:
        registry = cls(cores=Cores(settings.intra_op_threads))  # shared: the cores are, whichever model infers
        found = sorted(Path(model_dir).glob("*.json")) if Path(model_dir).is_dir() else []
        manifests = [path for path in found if is_manifest(path)]
        for path in sorted(set(found) - set(manifests)):
            log.info("not a manifest (no %s beside it, no onnx_file): %s", path.with_suffix(".onnx").name, path.name)
        if not manifests:
            registry.problems.append(f"no model manifests (*.json beside *.onnx) in {model_dir}")
        for path in manifests:
            try:
                model = load_model(path, settings, registry.cores)
            except ManifestError as exc:
                registry.problems.append(f"{path.name}: {exc}")
                continue
            except selfcheck.CheckFailed as exc:  # the other models serve; this one never answers wrongly
                registry.refused[exc.model] = exc.reason
                registry.refused_manifests[exc.model] = Manifest.load(path)
                log.error("model not served: %s", exc)
                continue
            if model.name in registry.models:
                registry.problems.append(f"{path.name}: duplicate model name {model.name!r}")
                continue
            registry.models[model.name] = model
        if settings.variant_timing_runs:
            registry.time_variants(settings.variant_timing_runs)
        registry.decide(settings)
        for problem in registry.problems:
            log.error("model not loaded: %s", problem)
        for model in registry.models.values():
            log.info("model ready: %s (%s, sha256 %s)", model.name, model.manifest.mode, model.manifest.sha256[:12])
        for mode, choice in registry.modes.items():
            log.info("mode %s answered by %s (GRASP_VARIANT=%s): %s", mode, choice.model.name, registry.variant,
                     choice.reason)
        for channels, choice in registry.defaults.items():
            if choice.model is not None:
                log.info("default for %s: %s (%s): %s", channels, choice.model.name, choice.basis, choice.reason)
        return registry

    def time_variants(self, runs: int) -> None:
        """Time each variant whose accuracy cost is small enough against its loaded source, one log line each."""
        for model in self.models.values():
            source = self.models.get(model.manifest.training.get("source_model", ""))
            if source is None or not variants.eligible(model.manifest):
                continue
            model.speed = variants.speed(source.sessions, model.sessions, model.manifest, runs)
            log.info("%s: %.2fx the throughput of %s on this CPU with every core busy, %.2fx for a lone request, "
                     "top-1 cost %.2f points", model.name, model.speed.loaded, source.name, model.speed.lone,
                     variants.cost_points(model.manifest))

    def decide(self, settings: Settings) -> None:
        """Who answers each mode and each channel set, once, for the registry's life: every variant's verdict under
        GRASP_VARIANT, then the defaults; a pinned default that nothing loaded fits is a problem (not ready), never
        a quiet fallback."""
        self.variant = settings.variant
        for model in self.models.values():
            if model.kind != "float32":
                model.verdict = variants.verdict(model.manifest, model.speed, settings.variant)
        self.modes = {mode: self._mode_choice(mode) for mode in sorted({m.manifest.mode for m in self.models.values()})}
        self.defaults = {CHANNEL_SETS[has_rgb]: self._default_choice(has_rgb, getattr(settings, setting),
                                                                     env_name(setting))
                         for has_rgb, setting in DEFAULT_PINS.items()}

    def mode_reason(self, model: LoadedModel) -> str:
        """Why a loaded model answers its mode, or why not."""
        choice = self.modes[model.manifest.mode]
        if choice.model is model:
            return choice.reason
        if model.verdict is not None and not model.verdict.serves:
            return model.verdict.reason
        return f"{choice.model.name} answers mode {model.manifest.mode}"

    def _mode_choice(self, mode: str) -> Choice:
        model = self.by_mode(mode)
        assert model is not None  # only modes of loaded models are asked for
        if model.verdict is not None:
            if model.verdict.serves:
                return Choice(model, model.verdict.basis, model.verdict.reason)
            return Choice(model, "only", f"no float32 model of mode {mode} is loaded ({model.verdict.reason})")
        # Why no variant serves: those of the pinned kind first, as their basis is the one that decided.
        losers = [(m.kind, m.verdict.basis, f"{m.name} does not serve: {m.verdict.reason}")
                  for m in self.models.values() if m.manifest.mode == mode and m.verdict is not None]
        losers += [(m.training.get("variant") or "float32", "refused", f"{name} is refused: {self.refused[name]}")
                   for name, m in sorted(self.refused_manifests.items()) if m.mode == mode]
        losers.sort(key=lambda loser: loser[0] != self.variant)
        notes = [text for _, _, text in losers] or [f"no variant of mode {mode} is loaded"]
        others = [m.name for m in self.models.values() if m.manifest.mode == mode and m.verdict is None]
        if len(others) > 1:
            notes.append(f"first by file name of the float32 models {', '.join(others)}")
        return Choice(model, losers[0][1] if losers else "only", "; ".join(notes))

    def _default_choice(self, has_rgb: bool, pin: str, setting: str) -> Choice:
        label = CHANNEL_SETS[has_rgb]
        if pin == "auto":
            fitting = [m for m in map(self.by_mode, PREFERENCE[has_rgb]) if m is not None]
            if not fitting:
                return Choice(None, "none", f"no loaded model takes {label}")
            best = max(fitting, key=lambda m: default_rank(m.manifest))
            if len(fitting) == 1:
                return Choice(best, "only", f"of the modes {label} feeds, only {best.manifest.mode} is served")
            ranked = ", ".join(f"{m.name} ({describe_rank(m.manifest)})" for m in fitting)
            return Choice(best, "ranked", f"ranked first by closed-loop success, then held-out top-1, of {ranked}")
        if pin in PREFERENCE[True]:  # a mode (the settings refuse an rgb mode for depth only)
            model = self.by_mode(pin)
            problem = f"{setting}={pin}: no model of mode {pin} is loaded" if model is None else None
            reason = f"pinned by {setting}={pin}, the model answering mode {pin}"
        else:
            model = self.models.get(pin)
            if model is None:
                loaded = ", ".join(self.models) or "none"
                why = f"refused: {self.refused[pin]}" if pin in self.refused else f"loaded: {loaded}"
                problem = f"{setting}={pin}: no model of that name is served ({why})"
            elif not has_rgb and model.manifest.mode != "depth":
                problem = f"{setting}={pin}: a {model.manifest.mode} model, which depth-only requests cannot feed"
                model = None
            else:
                problem = None
            reason = f"pinned by {setting}={pin}"
        if problem is not None:
            self.problems.append(problem)
            return Choice(None, "pinned", problem)
        return Choice(model, "pinned", reason)

    @property
    def ready(self) -> bool:
        return bool(self.models) and not self.problems

    def by_mode(self, mode: str) -> LoadedModel | None:
        """The model of that mode: a variant that earned it on this CPU, else the float32 original, whatever the
        names."""
        fitting = [m for m in self.models.values() if m.manifest.mode == mode]
        return min(fitting, key=lambda m: (not m.preferred, m.manifest.training.get("variant") is not None),
                   default=None)

    def default_for(self, has_rgb: bool) -> LoadedModel | None:
        """The model for the channels sent, as `decide` chose it: pinned, or the best ranked of the modes they
        feed (None before `decide`, or where nothing fits)."""
        choice = self.defaults.get(CHANNEL_SETS[has_rgb])
        return choice.model if choice is not None else None

    def choose(self, mode: str | None, has_rgb: bool, name: str | None = None) -> LoadedModel:
        """The model a request asked for, or the best one for the channels it sent (422 when none fits)."""
        if name is not None:
            model = self.models.get(name)
            if model is None:
                raise invalid(f"no model named {name!r} is loaded (loaded: {sorted(self.models)})", "options.model",
                              "unknown_model")
            if model.manifest.mode != "depth" and not has_rgb:
                raise invalid(f"model {name} needs an rgb image", "rgb", "missing_rgb")
            return model
        if mode is None:
            model = self.default_for(has_rgb)
            if model is None:
                raise invalid(f"no loaded model takes {'rgb + depth' if has_rgb else 'depth only'}", "options.mode",
                              "no_model")
            return model
        model = self.by_mode(mode)
        if model is None:
            loaded = sorted({m.manifest.mode for m in self.models.values()})
            raise invalid(f"no model for mode {mode!r} is loaded (loaded: {loaded})", "options.mode", "unknown_mode")
        if mode != "depth" and not has_rgb:
            raise invalid(f"mode {mode} needs an rgb image", "rgb", "missing_rgb")
        return model
