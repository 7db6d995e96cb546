"""Write app/common-passwords.txt: the passwords of 12 characters or more that guessing tools
try first, built from the patterns that top the public breach-frequency lists (a common word
or name, a keyboard walk, a digit run, a repeat, the product's and the site's own words, with
the usual suffixes). Our own list, under the project's licence; regenerate with
``python -m scripts.common_passwords`` after changing the words below.

Compared case-insensitively (app.auth folds case), so only lower case is written.
"""

from __future__ import annotations

from itertools import product
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "app" / "common-passwords.txt"
MIN_LENGTH = 12

WORDS = """
password passw0rd p@ssword p@ssw0rd passwort motdepasse contrasena senha parola wachtwoord
admin administrator adm1n root operator supervisor viewer user guest default changeme
letmein welcome welcome1 iloveyou trustno1 qwerty qwertz azerty asdf zxcv abc abcd abcdef
monkey dragon master shadow sunshine princess football baseball basketball soccer hockey
superman batman starwars pokemon computer internet secret freedom whatever michael jessica
charlie jordan thomas hunter ranger killer summer winter spring autumn love lovely angel
satcompass compass satellite satcom heading radar shelter koreasat antenna truck coastal
military army navy marine defense defence security system service server network
""".split()  # noqa: SIM905 - one word list, easier to read as text

SUFFIXES = ["", "1", "12", "123", "1234", "12345", "123456", "!", "1!", "123!", "@123", "#1",
            "01", "007", "69", "99", "2000", "2020", "2021", "2022", "2023", "2024", "2025",
            "2026", "2027", "123456789", "1234567890", "!!", "?"]  # fmt: skip

WALKS = [
    "1234567890", "0987654321", "qwertyuiop", "asdfghjkl", "zxcvbnm", "1qaz2wsx3edc",
    "qazwsxedc", "1q2w3e4r5t6y", "1q2w3e4r", "q1w2e3r4t5y6", "zaq12wsx", "!qaz@wsx",
    "qwertyuiopasdfghjkl", "azertyuiop", "qwertzuiop", "abcdefghijkl", "abcdefghijklmnop",
    "123qweasdzxc", "qweasdzxc", "123abc", "abc123", "a1b2c3d4e5f6", "147258369", "159753",
    "987654321", "123123123123", "12341234", "11223344", "112233445566", "aaaaaaaaaaaa",
]  # fmt: skip


def candidates() -> set[str]:
    out: set[str] = set()
    for w, s in product(WORDS, SUFFIXES):
        out.add(w + s)
        out.add(w + w + s)
        out.add(s + w)
    for a, b in product(WORDS[:24], WORDS[:24]):  # pairs of the commonest words
        out.add(a + b)
    for w, s in product(WALKS, SUFFIXES):
        out.add(w + s)
        out.add(w + w)
    for n in range(12, 21):  # digit runs and repeats of one character
        out.add(("1234567890" * 3)[:n])
        out.update(c * n for c in "0123456789abcxz!.")
    return {c.casefold() for c in out if len(c) >= MIN_LENGTH}


def main() -> None:
    lines = sorted(candidates())
    header = (
        "# Passwords refused by satcompass (app.auth.check_password_policy), one a line,\n"
        "# compared case-insensitively. Built by scripts/common_passwords.py from common\n"
        "# words, keyboard walks and suffixes; our own list, under the project's licence.\n"
    )
    OUT.write_text(header + "\n".join(lines) + "\n", encoding="utf-8")
    print(f"{OUT}: {len(lines)} passwords")


if __name__ == "__main__":
    main()
