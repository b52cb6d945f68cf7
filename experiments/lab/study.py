"""Study configs: what a participant plays, and each participant's trial plan from a seed.

A study is a small JSON file (docs/lab.md, "Study files"). Its keys:

  name              the study's name (stored with every trial)
  world             "paper" (``WorldConfig()``: masses 1-3 kg, pair strengths +-3) or
                    "bramley2018" (``physim.bramley.WORLD``: Bramley et al. 2018's units, masses
                    1 or 2 as densities, strengths lf = +-3 scaled by force_scale = pi r^2)
  question          "each" (every puck's mass, or every pair's force) or "ab" (pucks A and B
                    only: "Is A or B heavier?" / "What is the relationship between A and B?")
  conditions        {"split": "test" | "train", "indices": [...] (optional)}: physim's reference
                    conditions; or {"csv": PATH, "yoke": bool, "participants": [...]}: a table
                    with columns participant, world_id, m1..m4, lf1..lf6 and the four pucks'
                    start x1, y1, vx1, vy1, ..., vy4 (PATH relative to the repository unless
                    absolute; physim/data/bramley2018_conditions.csv is one); an optional
                    question column (mass | force) keeps a row to that task's blocks and an
                    optional practice column (0/1) to practice or test trials; participants
                    keeps those source participants' rows; with yoke, each participant plays
                    the rows of one source participant, drawn from their seed
  practice_conditions  the same form, for practice trials (default: the "train" split for
                    physim's conditions, the pool's own rows for a table)
  blocks            [{"task": "mass" | "force", "practice": P, "trials": N}, ...]
  shuffle_blocks    whether the block order is shuffled per participant (default true)
  passive_frames    frames that play before the person may act (default 40, the agents')
  trial_frames      frames after the passive window (default 960, the agents' budget)
  completion_url    where the page sends the participant at the end ("" for none)
  instructions      list of HTML pages shown first (optional)
  consent           HTML of the consent page (optional)

``plan(study, seed)`` turns a study and a participant's recorded seed into the list of trials
(practice first within each block), each a JSON-able dict with the start state, the truth
and the question.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import json
from pathlib import Path
from typing import Optional

import numpy as np

from physim import bramley
from physim.conditions import get_split
from physim.physics.config import WorldConfig
from physim.recorded import WORLDS, world_preset

REPO = Path(__file__).resolve().parents[2]
STUDIES = Path(__file__).resolve().parent / "studies"
QUESTIONS = ("each", "ab")
TASKS = ("mass", "force")
AB_CHOICES = {"mass": ["A", "same", "B"], "force": ["attract", "none", "repel"]}
PRESETS = {name: world_preset(name)[0] for name in WORLDS}
_KEYS = {"name", "title", "world", "question", "conditions", "practice_conditions", "blocks",
         "shuffle_blocks", "passive_frames", "trial_frames", "completion_url", "instructions",
         "consent", "debrief"}


class StudyError(ValueError):
    """A study file that cannot be run, with the reason."""


@dataclasses.dataclass(frozen=True)
class Study:
    name: str
    world: str
    question: str
    conditions: dict
    practice_conditions: Optional[dict]
    blocks: tuple
    shuffle_blocks: bool = True
    passive_frames: int = 40
    trial_frames: int = 960
    completion_url: str = ""
    title: str = "The puck world"
    instructions: tuple = ()
    consent: str = ""
    debrief: str = ""

    @property
    def world_config(self) -> WorldConfig:
        return PRESETS[self.world]

    @property
    def n_trials(self) -> int:
        return sum(b["practice"] + b["trials"] for b in self.blocks)

    @property
    def n_frames(self) -> int:
        """Rows of one trial's recording: the start state and one per step."""
        return self.passive_frames + self.trial_frames + 1

    def public(self) -> dict:
        """What the page needs: no truths (those travel with each trial)."""
        return dict(name=self.name, title=self.title, world=self.world, question=self.question,
                    n_trials=self.n_trials, passive_frames=self.passive_frames,
                    trial_frames=self.trial_frames, completion_url=self.completion_url,
                    instructions=list(self.instructions), consent=self.consent,
                    debrief=self.debrief, world_config=dataclasses.asdict(self.world_config))


def _int(d: dict, key: str, default: int, low: int) -> int:
    v = d.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise StudyError(f"study: {key} must be an integer >= {low}, got {v!r}")
    return v


def parse_study(d: dict) -> Study:
    """A Study from a JSON object; StudyError naming the first bad key."""
    if not isinstance(d, dict):
        raise StudyError("study: the file must hold one JSON object")
    unknown = sorted(set(d) - _KEYS)
    if unknown:
        raise StudyError(f"study: unknown keys {unknown} (known: {sorted(_KEYS)})")
    name = d.get("name")
    if not isinstance(name, str) or not name.strip():
        raise StudyError("study: name must be a non-empty string")
    world = d.get("world", "paper")
    if world not in WORLDS:
        raise StudyError(f"study: world must be one of {WORLDS}, got {world!r}")
    question = d.get("question", "each")
    if question not in QUESTIONS:
        raise StudyError(f"study: question must be one of {QUESTIONS}, got {question!r}")
    blocks = d.get("blocks")
    if not isinstance(blocks, list) or not blocks:
        raise StudyError("study: blocks must be a non-empty list")
    out = []
    for i, b in enumerate(blocks):
        if not isinstance(b, dict) or b.get("task") not in TASKS:
            raise StudyError(f"study: blocks[{i}].task must be one of {TASKS}")
        extra = sorted(set(b) - {"task", "practice", "trials"})
        if extra:
            raise StudyError(f"study: blocks[{i}] has unknown keys {extra}")
        out.append(dict(task=b["task"], practice=_int(b, "practice", 0, 0),
                        trials=_int(b, "trials", 1, 0)))
    if sum(b["practice"] + b["trials"] for b in out) < 1:
        raise StudyError("study: the blocks hold no trial")
    conds = d.get("conditions", {"split": "test"})
    _check_source(conds, "conditions")
    practice = d.get("practice_conditions")
    if practice is not None:
        _check_source(practice, "practice_conditions")
    for key in ("instructions",):
        v = d.get(key, [])
        if not isinstance(v, list) or not all(isinstance(p, str) for p in v):
            raise StudyError(f"study: {key} must be a list of HTML strings")
    for key in ("completion_url", "consent", "debrief", "title"):
        if not isinstance(d.get(key, ""), str):
            raise StudyError(f"study: {key} must be a string")
    study = Study(name=name, world=world, question=question, conditions=conds,
                  practice_conditions=practice, blocks=tuple(out),
                  shuffle_blocks=bool(d.get("shuffle_blocks", True)),
                  passive_frames=_int(d, "passive_frames", 40, 0),
                  trial_frames=_int(d, "trial_frames", 960, 10),
                  completion_url=d.get("completion_url", ""),
                  title=d.get("title", "The puck world"),
                  instructions=tuple(d.get("instructions", [])), consent=d.get("consent", ""),
                  debrief=d.get("debrief", ""))
    if study.n_frames > 20000:
        raise StudyError("study: passive_frames + trial_frames must stay below 20,000")
    # every block must be playable: enough conditions of its task (for every yoked source)
    for source in _sources(study) or [None]:
        for b in study.blocks:
            for practice_flag, n in ((True, b["practice"]), (False, b["trials"])):
                if n and len(_pool(study, b["task"], practice_flag, source)) < n:
                    raise StudyError(
                        f"study: a {b['task']} block asks for {n} "
                        f"{'practice' if practice_flag else 'test'} trials, but the conditions"
                        f"{'' if source is None else ' of ' + source} hold fewer")
    return study


def _check_source(src, key: str) -> None:
    if not isinstance(src, dict) or ("split" in src) == ("csv" in src):
        raise StudyError(f"study: {key} must be {{'split': ...}} or {{'csv': ...}}")
    if "split" in src:
        if src["split"] not in ("train", "test"):
            raise StudyError(f"study: {key}.split must be 'train' or 'test'")
        idx = src.get("indices")
        if idx is not None and (not isinstance(idx, list) or not idx
                                or not all(isinstance(i, int) and i >= 0 for i in idx)):
            raise StudyError(f"study: {key}.indices must be a non-empty list of indices")
        n = len(get_split(src["split"]))
        if idx and max(idx) >= n:
            raise StudyError(f"study: {key}.indices must lie in 0..{n - 1}")
    else:
        extra = sorted(set(src) - {"csv", "yoke", "participants"})
        if extra:
            raise StudyError(f"study: {key} has unknown keys {extra}")
        who = src.get("participants")
        if who is not None and (not isinstance(who, list) or not who
                                or not all(isinstance(p, str) for p in who)):
            raise StudyError(f"study: {key}.participants must be a non-empty list of names")
        path = csv_path(src["csv"])
        if not path.exists():
            raise StudyError(f"study: {key}.csv: no such file: {path}")
        read_table(path)  # raises StudyError on a bad table


def csv_path(name: str) -> Path:
    p = Path(name)
    return p if p.is_absolute() else REPO / p


def load_study(path=None) -> Study:
    """The study in a JSON file (default: physim's own task, studies/physim.json)."""
    path = Path(path) if path is not None else STUDIES / "physim.json"
    if not path.exists():
        raise StudyError(f"study: no such file: {path}")
    try:
        d = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise StudyError(f"study: {path} is not valid JSON: {e}") from None
    return parse_study(d)


_START_NAMES = [("x{k}", "y{k}", "vx{k}", "vy{k}"), ("o{k}_x", "o{k}_y", "o{k}_vx", "o{k}_vy"),
                ("frame1_o{k}.x", "frame1_o{k}.y", "frame1_o{k}.vx", "frame1_o{k}.vy"),
                ("x_{k}", "y_{k}", "vx_{k}", "vy_{k}")]


def _sources(study: Study) -> list[str]:
    """The source participants a yoked study draws from (empty unless yoked)."""
    src = study.conditions
    if "csv" not in src or not src.get("yoke"):
        return []
    keep = src.get("participants")
    return sorted({r["participant"] for r in read_table(csv_path(src["csv"]))
                   if not keep or r["participant"] in keep})


def read_table(path: Path) -> list[dict]:
    """Rows of a conditions table (module docstring), cached per file version."""
    path = Path(path)
    st = path.stat()
    return _read_table(path, st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=8)
def _read_table(path: Path, mtime: int, size: int) -> list[dict]:
    """Rows: participant, world_id, question (None where the table has none), masses [4],
    lf [6], pos [4, 2], vel [4, 2], practice (bool; False where the table has no such column).
    Callers must not change them (cached)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise StudyError(f"study: {path} holds no rows")
    cols = set(rows[0])
    need = {"participant", "m1", "m2", "m3", "m4"} | {f"lf{i}" for i in range(1, 7)}
    missing = sorted(need - cols)
    names = next((n for n in _START_NAMES if all(c.format(k=1) in cols for c in n)), None)
    if missing or names is None:
        raise StudyError(f"study: {path} lacks columns {missing or 'of the start state (x1, y1, vx1, vy1, ...)'}")
    out = []
    for i, r in enumerate(rows):
        try:
            out.append(dict(
                participant=r["participant"], world_id=r.get("world_id", ""),
                question=r.get("question") or None, masses=[float(r[f"m{k}"]) for k in range(1, 5)],
                lf=[float(r[f"lf{k}"]) for k in range(1, 7)],
                pos=[[float(r[names[0].format(k=k)]), float(r[names[1].format(k=k)])]
                     for k in range(1, 5)],
                vel=[[float(r[names[2].format(k=k)]), float(r[names[3].format(k=k)])]
                     for k in range(1, 5)],
                practice=str(r.get("practice", "0")).strip() in ("1", "True", "true")))
        except ValueError as e:
            raise StudyError(f"study: {path} row {i + 2}: {e}") from None
        if out[-1]["question"] not in TASKS + (None,):
            raise StudyError(f"study: {path} row {i + 2}: question must be mass or force")
    return out


def _pool(study: Study, task: str, practice: bool, source: Optional[str]) -> list[dict]:
    """Candidate trials (without the plan's order) for one block's practice or test part."""
    src = study.conditions
    if practice and study.practice_conditions is not None:
        src = study.practice_conditions
    elif practice:
        src = study.practice_conditions or ({"split": "train"} if "split" in src else src)
    if "split" in src:
        conds = get_split(src["split"])
        idx = src.get("indices") or list(range(len(conds)))
        return [dict(condition=int(i), pos=conds.pos[i].tolist(), vel=conds.vel[i].tolist(),
                     masses=conds.masses[i].tolist(), forces=conds.forces[i].tolist(),
                     source=f"{src['split']}:{i}") for i in idx]
    rows = read_table(csv_path(src["csv"]))
    out = []
    for i, r in enumerate(rows):
        if r["question"] not in (None, task):
            continue
        if source is not None and r["participant"] != source:
            continue
        if src.get("participants") and r["participant"] not in src["participants"]:
            continue
        if any(x["practice"] for x in rows) and r["practice"] != practice:
            continue  # a table that marks practice rows keeps them apart
        out.append(dict(condition=i, pos=r["pos"], vel=r["vel"], masses=r["masses"],
                        forces=bramley.force_matrix(r["lf"]).tolist(), world_id=r["world_id"],
                        source=f"{r['participant']}:{i}"))
    return out


def plan(study: Study, seed: int) -> list[dict]:
    """The trials of one participant, in order, from their seed (numpy's default_rng)."""
    rng = np.random.default_rng(seed)
    order = list(range(len(study.blocks)))
    if study.shuffle_blocks:
        order = [int(i) for i in rng.permutation(len(order))]
    source = None
    src = study.conditions
    if "csv" in src and src.get("yoke"):
        people = _sources(study)
        source = people[int(rng.integers(len(people)))]
    trials = []
    for b in order:
        block = study.blocks[b]
        for practice, n in ((True, block["practice"]), (False, block["trials"])):
            if not n:
                continue
            pool = _pool(study, block["task"], practice, source)
            pick = rng.permutation(len(pool))[:n]
            for i in pick:
                t = dict(pool[int(i)])
                t.update(task=block["task"], practice=practice, block=b, world=study.world,
                         question=study.question, passive_frames=study.passive_frames,
                         trial_frames=study.trial_frames)
                if study.question == "ab":
                    t["choices"] = AB_CHOICES[block["task"]]
                trials.append(t)
    for k, t in enumerate(trials):
        t["index"] = k
    return trials
