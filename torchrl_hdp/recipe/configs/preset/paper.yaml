# The paper's sizes and steps (a GPU job: on a GPU when one is visible).
train: {device: auto}
