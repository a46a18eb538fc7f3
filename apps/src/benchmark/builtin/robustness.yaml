# The built-in robustness suite (docs/benchmark.md): the paper's open questions as
# conditions, each scored by detectors trained once on the nominal Dataset 1 campaign,
# with one threshold fixed from that training data. Simulator results.
name: robustness
description: Detectors trained on nominal Dataset 1 data, scored on conditions the paper
  tested one at a time or left open (other punctures, other hole sizes, tip contact).
rig: sim:profile=paper-calibrated
seeds: [0, 1, 2]
training:
  plan: paper-dataset1
  recipe: dataset1
conditions:
  - name: nominal
    description: Dataset 1's held-out test split (single 1.06 mm punctures, tip free)
    plan: paper-dataset1
    recipe: dataset1
    split: test
  - name: neighbours-punctured
    description: Dataset 2, chamber 4 perturbed while chambers 3 and 5 are punctured
    plan: paper-dataset2
  - name: tip-contact
    description: Dataset 3, chamber 3 perturbed with the tip resting on a fixed object
    plan: paper-dataset3
  - name: hole-sizes
    description: single punctures of 0.51 and 2.00 mm in chambers 2, 4 and 6 (training saw 1.06 mm)
    plan:
      name: benchmark-hole-sizes
      description: Single punctures of other diameters than the training campaign's.
      blocks:
        - {name: working, condition: {punctures: {}}, chambers: [1, 2, 3, 4, 5, 6, 7], repetitions: 14}
        - {name: small-2, condition: {punctures: {2: 0.51}}, chambers: [2], repetitions: 16}
        - {name: small-4, condition: {punctures: {4: 0.51}}, chambers: [4], repetitions: 16}
        - {name: small-6, condition: {punctures: {6: 0.51}}, chambers: [6], repetitions: 16}
        - {name: large-2, condition: {punctures: {2: 2.0}}, chambers: [2], repetitions: 16}
        - {name: large-4, condition: {punctures: {4: 2.0}}, chambers: [4], repetitions: 16}
        - {name: large-6, condition: {punctures: {6: 2.0}}, chambers: [6], repetitions: 16}
  - name: two-punctures-apart
    description: chambers 2 (0.51 mm) and 6 (2.00 mm) punctured, chambers 1, 2, 4, 6 and 7 perturbed
    plan:
      name: benchmark-two-punctures-apart
      description: Two punctures of different diameters in chambers that are not neighbours.
      blocks:
        - name: two-apart
          condition: {punctures: {2: 0.51, 6: 2.0}}
          chambers: [1, 2, 4, 6, 7]
          repetitions: 20
  - name: three-punctures-adjacent
    description: chambers 3, 4 and 5 punctured (0.51, 1.06, 1.30 mm), chambers 2 to 6 perturbed
    plan:
      name: benchmark-three-punctures-adjacent
      description: Three adjacent punctures of different diameters.
      blocks:
        - name: three-adjacent
          condition: {punctures: {3: 0.51, 4: 1.06, 5: 1.30}}
          chambers: [2, 3, 4, 5, 6]
          repetitions: 20
  - name: contact-large-hole
    description: tip on the fixed object, chamber 5 intact and then punctured with 2.00 mm
    plan:
      name: benchmark-contact-large-hole
      description: Tip contact with a puncture in another chamber and of another size than Dataset 3's.
      blocks:
        - {name: contact-working, condition: {punctures: {}, contact: true}, chambers: [5], repetitions: 50}
        - {name: contact-punctured, condition: {punctures: {5: 2.0}, contact: true}, chambers: [5], repetitions: 50}
