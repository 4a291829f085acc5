"""The paper's reported final performance (docs/design.md §8: 1M env steps, mean +- SEM over
4 seeds; Tables 1 and 2 of the paper). Shown as "paper" columns beside ours in tables
with `reference: true`."""

# task -> method -> (mean, SEM)
PAPER = {
    "dmc/cartpole-swingup": {
        "sd-approx@persam-1": (730, 75), "as-input@persam-1": (565, 108),
        "naive-l2@persam-1": (719, 62), "no-sg@persam-1": (439, 81)},
    "dmc/cartpole-swingup-sparse": {
        "sd-approx@persam-1": (521, 92), "as-input@persam-1": (457, 151),
        "naive-l2@persam-1": (408, 114), "no-sg@persam-1": (112, 40)},
    "dmc/cheetah-run": {
        "sd-approx@persam-1": (619, 35), "as-input@persam-1": (524, 37),
        "naive-l2@persam-1": (486, 58), "no-sg@persam-1": (376, 50)},
    "dmc/hopper-stand": {
        "sd-approx@persam-1": (846, 27), "as-input@persam-1": (689, 39),
        "naive-l2@persam-1": (790, 51), "no-sg@persam-1": (587, 127)},
    "dmc/reacher-easy": {
        "sd-approx@persam-1": (597, 97), "as-input@persam-1": (642, 116),
        "naive-l2@persam-1": (415, 50), "no-sg@persam-1": (273, 74)},
    "dmc/walker-run": {
        "sd-approx@persam-1": (730, 13), "as-input@persam-1": (589, 28),
        "naive-l2@persam-1": (557, 51), "no-sg@persam-1": (407, 62)},
}
PAPER_SETTING = "paper: 1M env steps, DreamerV3 size S, 4 seeds"


def paper_value(task: str, method: str):
    """(mean, SEM) the paper reports, or None."""
    return PAPER.get(task, {}).get(method)


def paper_methods() -> set[str]:
    return {m for row in PAPER.values() for m in row}
