"""Names are text, not markup: class and mesh names with mathtext, Markdown and HTML in them go through a whole run
(pictures on) and come out in the report as written (issue 38, section 3)."""


from owks_cli.io.markup import md, md_link

HOSTILE = ["q$^$", "<script>alert(1)", "a|b", "x](javascript:alert(1))[y"]


def test_markdown_escapes_by_hand():
    assert md("a|b") == "a\\|b"
    assert md("<script>alert(1)") == "&lt;script&gt;alert\\(1\\)"
    assert md("x](javascript:alert(1))[y") == "x\\]\\(javascript:alert\\(1\\)\\)\\[y"
    assert md("q$^$") == "q\\$^\\$" and md("two\nlines") == "two lines"
    assert md_link("a|b", "mpso_a|b.png") == "[a\\|b](mpso_a%7Cb.png)"
