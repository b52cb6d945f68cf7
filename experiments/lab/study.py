"""Study configs: what a participant plays, and each participant's trial plan from a seed.

A study is a small JSON file (docs/lab.md, "Study files"). Its keys:

  name              the study's name (stored with every trial)
  world             "paper" (physim's units: masses 1-3 kg, pair strengths +-3) or
                    "bramley2018" (Bramley et al. 2018: masses 1 or 2 as densities, pair strengths
                    lf * pi * 0.25^2, so +-0.589 for lf = +-3; /work's human README, "Units")
  question          "each" (every puck's mass, or every pair's force) or "ab" (pucks A and B
                    only: "Is A or B heavier?" / "What is the relationship between A and B?")
  conditions        {"split": "test" | "train", "indices": [...] (optional)}: physim's reference
                    conditions; or {"csv": PATH, "yoke": bool}: a table with columns
                    participant, world_id, question, m1..m4, lf1..lf6 and the four pucks' start
                    x, y, vx, vy (PATH relative to the repository unless absolute); with
                    yoke, each participant plays one source participant's rows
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
import json
import math
from pathlib import Path
from typing import Optional

import numpy as np

from physim.conditions import get_split
from physim.physics.config import WorldConfig

REPO = Path(__file__).resolve().parents[2]
STUDIES = Path(__file__).resolve().parent / "studies"
WORLDS = ("paper", "bramley2018")
QUESTIONS = ("each", "ab")
TASKS = ("mass", "force")
AB_CHOICES = {"mass": ["A", "same", "B"], "force": ["attract", "none", "repel"]}
BRAMLEY_FORCE_UNIT = math.pi * 0.25**2  # their G on body masses = physim's s on densities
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
                    debrief=self.debrief, world_config=dataclasses.asdict(WorldConfig()))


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
    # every block must be playable: enough conditions of its task
    for b in study.blocks:
        for practice_flag, n in ((True, b["practice"]), (False, b["trials"])):
            if n and len(_pool(study, b["task"], practice_flag, None)) < n:
                raise StudyError(f"study: a {b['task']} block asks for {n} "
                                 f"{'practice' if practice_flag else 'test'} trials, but its "
                                 f"conditions hold fewer")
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


def read_table(path: Path) -> list[dict]:
    """Rows of a conditions table: participant, world_id, question, masses [4], lf [6],
    pos [4, 2], vel [4, 2], practice (bool; False where the table has no such column)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise StudyError(f"study: {path} holds no rows")
    cols = set(rows[0])
    need = {"participant", "question", "m1", "m2", "m3", "m4"} | {f"lf{i}" for i in range(1, 7)}
    missing = sorted(need - cols)
    names = next((n for n in _START_NAMES if all(c.format(k=1) in cols for c in n)), None)
    if missing or names is None:
        raise StudyError(f"study: {path} lacks columns {missing or 'of the start state (x1, y1, vx1, vy1, ...)'}")
    out = []
    for i, r in enumerate(rows):
        try:
            out.append(dict(
                participant=r["participant"], world_id=r.get("world_id", ""),
                question=r["question"], masses=[float(r[f"m{k}"]) for k in range(1, 5)],
                lf=[float(r[f"lf{k}"]) for k in range(1, 7)],
                pos=[[float(r[names[0].format(k=k)]), float(r[names[1].format(k=k)])]
                     for k in range(1, 5)],
                vel=[[float(r[names[2].format(k=k)]), float(r[names[3].format(k=k)])]
                     for k in range(1, 5)],
                practice=str(r.get("practice", "0")).strip() in ("1", "True", "true")))
        except ValueError as e:
            raise StudyError(f"study: {path} row {i + 2}: {e}") from None
        if out[-1]["question"] not in TASKS:
            raise StudyError(f"study: {path} row {i + 2}: question must be mass or force")
    return out


def _pool(study: Study, task: str, practice: bool, source: Optional[str]) -> list[dict]:
    """Candidate trials (without the plan's order) for one block's practice or test part."""
    src = study.conditions
    if practice:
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
        if r["question"] != task or (source is not None and r["participant"] != source):
            continue
        if any(x["practice"] for x in rows) and r["practice"] != practice:
            continue  # a table that marks practice rows keeps them apart
        out.append(dict(condition=i, pos=r["pos"], vel=r["vel"], masses=r["masses"],
                        forces=_lf_matrix(r["lf"], study.world), world_id=r["world_id"],
                        source=f"{r['participant']}:{i}"))
    return out


def _lf_matrix(lf, world: str) -> list:
    """lf1..lf6 (pairs in physim's PAIRS order) -> the symmetric strength matrix."""
    scale = BRAMLEY_FORCE_UNIT if world == "bramley2018" else 1.0
    f = np.zeros((4, 4))
    iu = np.triu_indices(4, 1)
    f[iu] = np.asarray(lf) * scale
    return (f + f.T).tolist()


def plan(study: Study, seed: int) -> list[dict]:
    """The trials of one participant, in order, from their seed (numpy's default_rng)."""
    rng = np.random.default_rng(seed)
    order = list(range(len(study.blocks)))
    if study.shuffle_blocks:
        order = [int(i) for i in rng.permutation(len(order))]
    source = None
    src = study.conditions
    if "csv" in src and src.get("yoke"):
        people = sorted({r["participant"] for r in read_table(csv_path(src["csv"]))})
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
