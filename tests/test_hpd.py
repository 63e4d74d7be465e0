"""The HPD / PDDL reader: the shared files, hand-counted groundings, and malformed input."""

from __future__ import annotations

import glob
import os
import random
import re
from pathlib import Path

import pytest

import gtpmip
from gtpmip.cli.main import main
from gtpmip.dsl.errors import (
    ArityError,
    DslError,
    NonConvexError,
    ParseError,
    TypeMismatchError,
    UnknownNameError,
    UnsupportedError,
)
from gtpmip.hfg.ground import ground

from .conftest import SHARED, locate, shared_path


def _pairs():
    pairs = []
    for d in sorted(glob.glob(str(SHARED / "hpd" / "**" / "domain.hpd"), recursive=True)):
        pairs.append((d, d.replace("domain.hpd", "problem.hpd")))
    for d in sorted(glob.glob(str(SHARED / "benchmarks" / "pddl" / "*" / "domain.pddl"))):
        for p in sorted(glob.glob(os.path.join(os.path.dirname(d), "*.pddl"))):
            if not p.endswith("domain.pddl"):
                pairs.append((d, p))
    return pairs or [pytest.param(None, None, marks=pytest.mark.skip(reason=f"no shared data at {SHARED}"))]


@pytest.mark.parametrize("domain, problem", _pairs(),
                         ids=lambda p: os.path.relpath(p, SHARED) if p else "none")
def test_check_succeeds_on_every_shared_pair(domain, problem, capsys):
    assert main(["check", domain, problem]) == 0
    out = capsys.readouterr().out
    assert "grounded actions" in out and "constraints" in out


HAND_COUNTS = {
    # blocks-4-0: 4 blocks; on 16 + ontable 4 + clear 4 + holding 4 + handempty = 29 atoms;
    # pick-up 4, put-down 4, stack 4*4, unstack 4*4.
    ("benchmarks/pddl/blocks/domain.pddl", "benchmarks/pddl/blocks/probBLOCKS-4-0.pddl"):
        dict(objects=4, atoms=29, actions=40, state_entries=0, constraints=0),
    # gripper prob01: 2 rooms, 4 balls, 2 grippers; at-robby 2 + at 8 + free 2 + carry 8 = 20 atoms;
    # move 2*2, pick 4*2*2, drop 4*2*2 (room/ball/gripper are static, 8 facts).
    ("benchmarks/pddl/gripper/domain.pddl", "benchmarks/pddl/gripper/prob01.pddl"):
        dict(objects=8, atoms=20, actions=36, static_facts=8, state_entries=0),
    # task 3: 9 boxes; handempty + holding 9 + laid 9 = 19 atoms; pick 9, place 9, move 1, move_holding 9;
    # state xr, yr + 2 per box = 20; guards: pick 9 + place 9; effects: pick 2*9, place 2*9, move 2,
    # move_holding 4*9 = 74; letter I: 4 rows per place = 36; goal 2; separation 9*8/2 = 36 pairs.
    ("hpd/paper/task3/domain.hpd", "hpd/paper/task3/problem.hpd"):
        dict(objects=9, atoms=19, actions=28, state_entries=20, controls=38, guards=18, effects=74,
             conditioned=36, goal_constraints=2, separation_pairs=36, constraints=166),
    # serve: 2 items; goal fixes robot and both items (6 equalities); the (x==0) item is a dummy.
    ("hpd/paper/serve/domain.hpd", "hpd/paper/serve/problem.hpd"):
        dict(objects=2, atoms=5, actions=7, state_entries=6, guards=4, effects=18, conditioned=0,
             goal_constraints=6, task_constraints=0, separation_pairs=1),
    # the HPD.jl example: its two external items are state invariants (always), 1 each.
    ("hpd/hpdjl-example/domain.hpd", "hpd/hpdjl-example/problem.hpd"):
        dict(objects=1, atoms=3, actions=4, state_entries=4, task_constraints=2, goal_constraints=4),
}


@pytest.mark.parametrize("pair", list(HAND_COUNTS), ids=lambda p: p[1])
def test_grounded_counts_match_hand_counts(pair):
    d, p = (shared_path(*x.split("/")) for x in pair)
    summary = ground(gtpmip.load(str(d), str(p))).summary()
    for key, expected in HAND_COUNTS[pair].items():
        assert summary[key] == expected, key


def test_hpd_meaning_of_task3():
    d = shared_path("hpd", "paper", "task3", "domain.hpd")
    ir = gtpmip.load(str(d), str(d).replace("domain", "problem"))
    move = ir.domain.action("move")
    assert [(c.name, c.lower[0], c.upper[0]) for c in move.controls] == [("vx", -1.5, 1.5), ("vy", -1.5, 1.5)]
    hold = {str(s): str(e) for s, e in ir.domain.action("move_holding").effects}
    assert hold["x0"] == "vx + xr"  # the held box travels with the robot (post-move position)
    place = ir.domain.action("place")
    assert [c.name for c in place.controls] == ["xg", "yg"]
    (tc,) = ir.task_constraints
    assert tc.when == "action" and tc.action == "place" and len(tc.regions) == 1
    assert str(ir.objective.stage) == "delta(xr)**2 + delta(yr)**2"
    assert ir.separations[0].min_distance == 0.5 and len(ir.separations[0].objects) == 9


def test_task2_letter_is_a_union_of_four_segments():
    d = shared_path("hpd", "paper", "task2", "domain.hpd")
    ir = gtpmip.load(str(d), str(d).replace("domain", "problem"))
    (tc,) = ir.task_constraints
    assert [len(r) for r in tc.regions] == [4, 4, 6, 6]


# ---------------------------------------------------------------- malformed input

DOMAIN = """(define (domain west)
(:predicates (handempty) (holding ?obj) (laid ?obj))
(:action pick
    :parameters (?obj)
    :precondition (and (handempty))
    :continuous_precondition (math (|xr-xo|**2+|yr-yo|**2<=0.25))
    :dynamics ()
    :continuous_effect (math (xo==xr) (yo==yr))
    :effect (and (holding ?obj) (not (handempty))))
(:action move
    :parameters ()
    :precondition (and (handempty))
    :continuous_precondition ()
    :dynamics (math (xr==vx*t) (yr==vy*t))
    :continuous_effect ()
    :effect (and (handempty)))
)"""

PROBLEM = """(define (problem p1)
    (:domain west)
    (:objects b1 b2)
    (:init (handempty))
    (:goal (and (holding b1)))
    (:continuous_inits (math (xr==0.1) (yr==0.1) (xb1==1.0) (yb1==1.0) (xb2==2.0) (yb2==2.0)
                             (vxmin==-1.5) (vxmax==1.5) (vymin==-1.5) (vymax==1.5)))
    (:continuous_goals (math (xr==1.0) (yr==1.0)))
    (:objective_function (math (xr**2+yr**2)))
)"""

STRIPS = """(define (domain typed)
  (:requirements :strips :typing)
  (:types block table)
  (:predicates (on ?x - block ?y - block) (clear ?x - block) (at ?t - table))
  (:action put
     :parameters (?x - block ?y - block)
     :precondition (and (clear ?x) (clear ?y))
     :effect (and (on ?x ?y) (not (clear ?y)))))"""


def _write(tmp_path: Path, domain: str, problem: str = PROBLEM):
    d, p = tmp_path / "domain.hpd", tmp_path / "problem.hpd"
    d.write_text(domain)
    p.write_text(problem)
    return str(d), str(p)


def test_the_valid_fixture_loads(tmp_path):
    ir = gtpmip.load(*_write(tmp_path, DOMAIN))
    assert ground(ir).summary()["actions"] == 3


# Each case: (which file, old text, new text, error type, message fragment, text located, occurrence).
MALFORMED = [
    ("domain", "(laid ?obj))\n", "(laid ?obj)\n", ParseError, "never closed", "(define", 0),
    ("domain", "(not (handempty))))\n(:action move", "(not (handempty)))))\n(:action move", ParseError,
     "expected the end of the file", "(:action move", 0),
    ("domain", "(and (handempty))\n    :continuous_precondition (math (|", "(and (handy))\n    "
     ":continuous_precondition (math (|", UnknownNameError, "unknown predicate 'handy'", "handy", 0),
    ("domain", "(holding ?obj) (not", "(holding ?obj ?obj) (not", ArityError,
     "'holding' takes 1 argument(s), got 2", "(holding ?obj ?obj)", 0),
    ("domain", "(define (domain west)", "(define (domain west)\n(:requirements :fluents)",
     UnsupportedError, "requirement ':fluents' is not supported", ":fluents", 0),
    ("domain", "(and (handempty))\n    :continuous_precondition (math (|",
     "(or (handempty))\n    :continuous_precondition (math (|", UnsupportedError,
     "disjunctive preconditions ('or')", "(or", 0),
    ("domain", ":precondition (and (handempty))\n    :continuous_precondition (math (|",
     ":precond (and (handempty))\n    :continuous_precondition (math (|", ParseError,
     "unknown action field ':precond'", ":precond", 0),
    ("problem", "(:domain west)", "(:domain east)", DslError, "for domain 'east'", "east", 0),
    ("problem", "(:init (handempty))", "(:init (handempty) (laid b7))", UnknownNameError,
     "unknown object 'b7'", "b7", 0),
    ("problem", "(xr==1.0) (yr==1.0)", "(xr==) (yr==1.0)", ParseError,
     "expected a number, a name, '(' or '|' but found the end of the formula", ") (yr==1.0)", 0),
    ("problem", "(xr==1.0) (yr==1.0)", "(xr=1.0) (yr==1.0)", ParseError, "write '=='", "=1.0) (yr", 0),
    ("problem", "(xr==0.1) (yr==0.1)", "(xr==1e999) (yr==0.1)", ParseError,
     "the number 1e999 is too large for a float", "1e999", 0),
    ("domain", "(|xr-xo|**2+|yr-yo|**2<=0.25)", "(xr*yr<=0.25)", NonConvexError,
     "the term 'xr*yr' makes the quadratic form indefinite", "xr*yr", 0),
    ("problem", "(xr==1.0) (yr==1.0)", "(xr==1.0) (zz==1.0)", UnknownNameError, "unknown name 'zz'",
     "zz", 0),
    ("domain", "(xr==vx*t) (yr==vy*t)", "(xr==vx) (yr==vy*t)", DslError, "a rate times t", "(xr==vx)", 0),
    ("problem", "(math (xr==0.1)", "(math (xr<=0.1)", ParseError, "expected 'name == number'",
     "(xr<=0.1)", 0),
    ("problem", "(xr==1.0) (yr==1.0)", "(xr**2==1.0) (yr==1.0)", NonConvexError,
     "equality may not contain the nonlinear term", "xr**2", 0),
    ("domain", ":dynamics ()\n    :continuous_effect (math (xo==xr)",
     ":dynamics ()\n    :continuous_effect (math (xo==xr*xr)", DslError, "not affine", "(xo==xr*xr)", 0),
    ("problem", "(:objects b1 b2)", "(:objects b1 b2)\n    (:metric minimize (total-cost))",
     UnsupportedError, "':metric' is not supported", "(:metric", 0),
    # a name declared twice is refused, as the Python DSL refuses it, at the second declaration
    ("domain", "(define (domain west)", "(define (domain west)\n(:types box box)", DslError,
     "type 'box' is declared twice (first at ", "box)", 0),
    ("domain", "(laid ?obj))\n", "(laid ?obj) (holding ?x))\n", DslError,
     "predicate 'holding' is declared twice (first at ", "holding ?x", 0),
    ("domain", "(:action move", "(:action pick :parameters () :effect (and (handempty)))\n(:action move",
     DslError, "action 'pick' is declared twice (first at ", "pick :parameters ()", 0),
    ("domain", ":parameters (?obj)\n", ":parameters (?obj ?obj)\n", DslError,
     "in action 'pick', the parameter '?obj' is declared twice", "?obj)\n    :precondition", 0),
    ("domain", ":dynamics ()\n", ":dynamics ()\n    :dynamics ()\n", DslError,
     "in action 'pick', the field ':dynamics' is given twice", ":dynamics ()\n    :continuous_effect", 0),
    ("problem", "(:objects b1 b2)", "(:objects b1 b2 b1)", DslError, "object 'b1' is declared twice",
     "b1)", 0),
    ("problem", "(xb2==2.0)", "(xb2==2.0) (xb2==3.0)", DslError,
     "the initial value of 'xb2' is given twice", "(xb2==3.0)", 0),
]


@pytest.mark.parametrize("case", MALFORMED, ids=lambda c: f"{c[3].__name__}:{c[4][:30]}")
def test_malformed_hpd_is_reported_with_type_message_and_location(tmp_path, case):
    which, old, new, etype, fragment, located, nth = case
    texts = {"domain": DOMAIN, "problem": PROBLEM}
    assert old in texts[which], "fixture drifted"
    texts[which] = texts[which].replace(old, new, 1)
    d, p = _write(tmp_path, texts["domain"], texts["problem"])
    with pytest.raises(etype) as err:
        gtpmip.load(d, p)
    e = err.value
    assert fragment in str(e)
    assert e.location is not None and e.location.file == (d if which == "domain" else p)
    assert (e.location.line, e.location.column) == locate(texts[which], located, nth)


def test_values_and_parameters_that_a_misspelt_name_leaves_unread_are_noted(tmp_path, capsys):
    assert not [n for n in gtpmip.load(*_write(tmp_path, DOMAIN)).notes if "reads" in n or "names the" in n]
    misspelt = PROBLEM.replace("(xr==0.1)", "(xrr==0.1)")
    ir = gtpmip.load(*_write(tmp_path, DOMAIN, misspelt))
    assert "no initial value for xr" in ir.notes and "no formula reads the values given to xrr" in ir.notes
    d, p = _write(tmp_path, DOMAIN.replace("(yo==yr))", "(yo==yrr))"))
    (note,) = [n for n in gtpmip.load(d, p).notes if "names the" in n]
    assert note == (f"{d}:{locate(DOMAIN, 'pick')[0]}:{locate(DOMAIN, 'pick')[1]}: in action 'pick', no guard and "
                    "no :external_constraints item names the parameter 'yrr', so its effects may set any value")
    assert main(["solve", d, p, "--time-limit", "20"]) == 0  # the solve shows the reader's notes too
    assert "note: " + note in capsys.readouterr().out


def _mutated(text: str, rng: random.Random) -> str:
    """``text`` with one token (a name, a number, a parenthesis) deleted, doubled or replaced by
    another of its tokens, one character replaced by another of the languages' characters, or the
    text cut short."""
    spans = [m.span() for m in re.finditer(r"\(|\)|[^\s()]+", text)]
    (a, b), (c, d) = rng.choice(spans), rng.choice(spans)
    i = rng.randrange(len(text))
    return rng.choice([text[:a] + text[b:], text[:b] + " " + text[a:b] + text[b:], text[:a] + text[c:d] + text[b:],
                       text[:a], text[:i] + rng.choice("()|*+-/<=>&.0?x: ") + text[i + 1:]])


def test_mutated_files_load_or_fail_with_an_error_that_says_where(tmp_path):
    rng = random.Random(5)
    loaded = located = 0
    for _ in range(1000):
        texts = {"domain": DOMAIN, "problem": PROBLEM}
        which = rng.choice(sorted(texts))
        texts[which] = _mutated(texts[which], rng)
        try:
            ground(gtpmip.load(*_write(tmp_path, texts["domain"], texts["problem"])))
            loaded += 1
        except DslError as err:  # anything else escapes and fails the test
            assert err.location is not None or err.action is not None, str(err)
            located += 1
    assert loaded > 0 and located > 700


def test_typed_strips_type_mismatch_is_located(tmp_path):
    bad = STRIPS.replace("(clear ?x) (clear ?y)", "(clear ?x) (at ?y)")
    prob = "(define (problem q) (:domain typed) (:objects a b - block) (:init (clear a)) (:goal (on a b)))"
    d, p = _write(tmp_path, bad, prob)
    with pytest.raises(TypeMismatchError, match="argument 1 of 'at' has type 'block', expected 'table'") as err:
        gtpmip.load(d, p)
    assert (err.value.location.line, err.value.location.column) == locate(bad, "?y))")


def test_unknown_type_in_objects_is_located(tmp_path):
    prob = "(define (problem q) (:domain typed) (:objects a b - brick) (:init) (:goal (on a b)))"
    d, p = _write(tmp_path, STRIPS, prob)
    with pytest.raises(UnknownNameError, match="unknown type 'brick'") as err:
        gtpmip.load(d, p)
    assert (err.value.location.line, err.value.location.column) == locate(prob, "a b - brick")


def test_typed_strips_grounds_only_type_correct_actions(tmp_path):
    prob = ("(define (problem q) (:domain typed) (:objects a b c - block t1 - table)"
            " (:init (clear a) (clear b)) (:goal (on a b)))")
    task = ground(gtpmip.load(*_write(tmp_path, STRIPS, prob)))
    assert task.summary()["actions"] == 9  # 3 blocks x 3 blocks; the table never binds


def test_equality_prunes_groundings(tmp_path):
    dom = STRIPS.replace(":typing)", ":typing :equality)").replace(
        "(and (clear ?x) (clear ?y))", "(and (clear ?x) (clear ?y) (not (= ?x ?y)))")
    prob = "(define (problem q) (:domain typed) (:objects a b c - block) (:init (clear a)) (:goal (on a b)))"
    assert ground(gtpmip.load(*_write(tmp_path, dom, prob))).summary()["actions"] == 6


def test_cli_prints_one_line_errors_without_traceback(tmp_path, capsys):
    d, p = _write(tmp_path, DOMAIN.replace("(handempty))\n    :continuous_precondition (math (|",
                                           "(handy))\n    :continuous_precondition (math (|"))
    assert main(["check", d, p]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err
    assert f"{d}:5:" in err and "unknown predicate 'handy'" in err


@pytest.mark.parametrize("suffix", ["hpd", "pddl"])
def test_a_file_that_is_not_utf8_is_refused_at_its_byte(tmp_path, suffix, capsys):
    """A Latin-1 comment ended in a UnicodeDecodeError traceback."""
    path = tmp_path / f"domain.{suffix}"
    path.write_bytes(b"(define (domain x)\n  ; caf\xe9\n  (:requirements :strips))\n")
    assert main(["check", str(path), str(path)]) == 2
    assert capsys.readouterr().err.strip() == f"error: {path}:2:8: the file is not UTF-8 text (byte 0xe9)"


def test_missing_file_is_a_clear_error(tmp_path, capsys):
    assert main(["check", str(tmp_path / "nope.hpd"), str(tmp_path / "nope2.hpd")]) == 2
    assert "cannot read" in capsys.readouterr().err
