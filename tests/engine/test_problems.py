from labelgen.engine.problems import failures_words, hint_lines, problem_line, split_index_problems

REPORT = {"failures": [{"name": "0001/a", "kind": "nan_depth", "message": "all NaN", "path": "d/a.h5"}],
          "index_problems": [{"name": "0001/b", "kind": "missing_image", "message": "no image", "path": "i/b.jpg"},
                             {"kind": "bad_scene_info", "message": "not a zip file", "path": "si/0002.npz"}]}


def test_index_problems_of_no_one_sample_are_counted_apart_and_listed_as_such():
    left_out, other = split_index_problems(REPORT)
    assert [p["name"] for p in left_out] == ["0001/b"] and [p["path"] for p in other] == ["si/0002.npz"]
    assert failures_words(REPORT) == ("2 failure(s) (1 left out at indexing), 1 index problem(s) of whole files "
                                      "or pairs")
    assert failures_words({"failures": []}) == "0 failure(s) (0 left out at indexing)"
    assert problem_line(other[0]) == "index problem: [bad_scene_info] not a zip file (si/0002.npz)"
    assert problem_line(REPORT["failures"][0]) == "failed 0001/a: [nan_depth] all NaN (d/a.h5)"


def test_each_kind_s_fix_is_listed_once_in_the_order_of_first_appearance():
    problems = [{"kind": "b", "hint": "fix b"}, {"kind": "a", "hint": "fix a"}, {"kind": "b", "hint": "fix b"},
                {"kind": "c"}]
    assert hint_lines(problems) == ["fix [b]: fix b", "fix [a]: fix a"]
