# The built-in robustness suite (docs/benchmark.md): the paper's open questions as
# conditions, each scored by detectors trained once on the nominal Dataset 1 campaign,
# with one threshold fixed from that training data. Simulator results.
name: robustness
description: Detectors trained on nominal Dataset 1 data, scored on conditions the paper
  tested one at a time or left open (other punctures, other hole sizes, tip contact,
  other elastomers, a growing puncture, time-varying loads, a moving contact,
  temperature drift, a shifted IMU mount, 5- and 9-chamber actuators).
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
  - name: elastomer-00-30
    description: an actuator of Ecoflex 00-30 instead of the training's Ecoflex 00-50; 1.06 mm punctures in chambers 2, 4, 6
    plan:
      name: benchmark-elastomer-00-30
      description: The actuator cast in Ecoflex 00-30.
      blocks:
        - {name: working, condition: {punctures: {}, elastomer: ecoflex-00-30}, chambers: [1, 2, 3, 4, 5, 6, 7], repetitions: 8}
        - {name: punctured-2, condition: {punctures: {2: 1.06}, elastomer: ecoflex-00-30}, chambers: [2], repetitions: 16}
        - {name: punctured-4, condition: {punctures: {4: 1.06}, elastomer: ecoflex-00-30}, chambers: [4], repetitions: 16}
        - {name: punctured-6, condition: {punctures: {6: 1.06}, elastomer: ecoflex-00-30}, chambers: [6], repetitions: 16}
  - name: elastomer-00-35
    description: an actuator of Ecoflex 00-35 instead of the training's Ecoflex 00-50; 1.06 mm punctures in chambers 2, 4, 6
    plan:
      name: benchmark-elastomer-00-35
      description: The actuator cast in Ecoflex 00-35.
      blocks:
        - {name: working, condition: {punctures: {}, elastomer: ecoflex-00-35}, chambers: [1, 2, 3, 4, 5, 6, 7], repetitions: 8}
        - {name: punctured-2, condition: {punctures: {2: 1.06}, elastomer: ecoflex-00-35}, chambers: [2], repetitions: 16}
        - {name: punctured-4, condition: {punctures: {4: 1.06}, elastomer: ecoflex-00-35}, chambers: [4], repetitions: 16}
        - {name: punctured-6, condition: {punctures: {6: 1.06}, elastomer: ecoflex-00-35}, chambers: [6], repetitions: 16}
  - name: elastomer-00-10
    description: an actuator of Ecoflex 00-10 instead of the training's Ecoflex 00-50; 1.06 mm punctures in chambers 2, 4, 6
    plan:
      name: benchmark-elastomer-00-10
      description: The actuator cast in Ecoflex 00-10.
      blocks:
        - {name: working, condition: {punctures: {}, elastomer: ecoflex-00-10}, chambers: [1, 2, 3, 4, 5, 6, 7], repetitions: 8}
        - {name: punctured-2, condition: {punctures: {2: 1.06}, elastomer: ecoflex-00-10}, chambers: [2], repetitions: 16}
        - {name: punctured-4, condition: {punctures: {4: 1.06}, elastomer: ecoflex-00-10}, chambers: [4], repetitions: 16}
        - {name: punctured-6, condition: {punctures: {6: 1.06}, elastomer: ecoflex-00-10}, chambers: [6], repetitions: 16}
  - name: elastomer-gelatin
    description: an actuator of a gelatin-like hydrogel instead of the training's Ecoflex 00-50; 1.06 mm punctures in chambers 2, 4, 6
    plan:
      name: benchmark-elastomer-gelatin
      description: The actuator cast in a gelatin-like hydrogel.
      blocks:
        - {name: working, condition: {punctures: {}, elastomer: gelatin}, chambers: [1, 2, 3, 4, 5, 6, 7], repetitions: 8}
        - {name: punctured-2, condition: {punctures: {2: 1.06}, elastomer: gelatin}, chambers: [2], repetitions: 16}
        - {name: punctured-4, condition: {punctures: {4: 1.06}, elastomer: gelatin}, chambers: [4], repetitions: 16}
        - {name: punctured-6, condition: {punctures: {6: 1.06}, elastomer: gelatin}, chambers: [6], repetitions: 16}
  - name: tip-load-varying
    description: a tip load ramping from 0 to 0.05 N over each block, with 0.01 N at 2 Hz on top
    plan:
      name: benchmark-tip-load-varying
      description: A time-varying load on the tip.
      blocks:
        - {name: working, condition: {punctures: {}, tip_load: {force_n: 0.0, end_force_n: 0.05, amplitude_n: 0.01, frequency_hz: 2}}, chambers: [1, 2, 3, 4, 5, 6, 7], repetitions: 8}
        - {name: punctured-2, condition: {punctures: {2: 1.06}, tip_load: {force_n: 0.0, end_force_n: 0.05, amplitude_n: 0.01, frequency_hz: 2}}, chambers: [2], repetitions: 16}
        - {name: punctured-4, condition: {punctures: {4: 1.06}, tip_load: {force_n: 0.0, end_force_n: 0.05, amplitude_n: 0.01, frequency_hz: 2}}, chambers: [4], repetitions: 16}
        - {name: punctured-6, condition: {punctures: {6: 1.06}, tip_load: {force_n: 0.0, end_force_n: 0.05, amplitude_n: 0.01, frequency_hz: 2}}, chambers: [6], repetitions: 16}
  - name: temperature-drift
    description: the actuator warming from the lab's 20 C by up to 10 K over each block
    plan:
      name: benchmark-temperature-drift
      description: A temperature drift over the campaign.
      blocks:
        - {name: working, condition: {punctures: {}, temperature: {offset_k: 0, end_offset_k: 10}}, chambers: [1, 2, 3, 4, 5, 6, 7], repetitions: 8}
        - {name: punctured-2, condition: {punctures: {2: 1.06}, temperature: {offset_k: 0, end_offset_k: 10}}, chambers: [2], repetitions: 16}
        - {name: punctured-4, condition: {punctures: {4: 1.06}, temperature: {offset_k: 0, end_offset_k: 10}}, chambers: [4], repetitions: 16}
        - {name: punctured-6, condition: {punctures: {6: 1.06}, temperature: {offset_k: 0, end_offset_k: 10}}, chambers: [6], repetitions: 16}
  - name: imu-mount-shifted
    description: the IMU glued 10 mm from the tip and turned 15 degrees about z
    plan:
      name: benchmark-imu-mount-shifted
      description: A shifted and turned IMU mount.
      blocks:
        - {name: working, condition: {punctures: {}, imu_mount: {offset_mm: 10, rotation_deg: [0, 0, 15]}}, chambers: [1, 2, 3, 4, 5, 6, 7], repetitions: 8}
        - {name: punctured-2, condition: {punctures: {2: 1.06}, imu_mount: {offset_mm: 10, rotation_deg: [0, 0, 15]}}, chambers: [2], repetitions: 16}
        - {name: punctured-4, condition: {punctures: {4: 1.06}, imu_mount: {offset_mm: 10, rotation_deg: [0, 0, 15]}}, chambers: [4], repetitions: 16}
        - {name: punctured-6, condition: {punctures: {6: 1.06}, imu_mount: {offset_mm: 10, rotation_deg: [0, 0, 15]}}, chambers: [6], repetitions: 16}
  - name: growing-puncture
    description: chamber 4's hole grows from 0.51 mm by 0.02 mm per episode up to 2.00 mm; chambers 1, 4, 7 perturbed
    plan:
      name: benchmark-growing-puncture
      description: A puncture that grows during the campaign.
      blocks:
        - name: growing
          condition: {punctures: {4: 0.51}, puncture_growth: {mm_per_episode: 0.02, max_mm: 2.0}}
          chambers: [1, 4, 7]
          repetitions: 30
  - name: moving-contact
    description: tip on an object that moves 0 to 2 mm towards the actuator over each block, vibrating 0.3 mm at 3 Hz; chamber 3
    plan:
      name: benchmark-moving-contact
      description: Tip contact with an object that moves during the sweep.
      blocks:
        - {name: working, condition: {punctures: {}, contact: true, contact_motion: {shift_mm: 0, end_shift_mm: 2, amplitude_mm: 0.3, frequency_hz: 3}}, chambers: [3], repetitions: 50}
        - {name: punctured, condition: {punctures: {3: 1.06}, contact: true, contact_motion: {shift_mm: 0, end_shift_mm: 2, amplitude_mm: 0.3, frequency_hz: 3}}, chambers: [3], repetitions: 50}
  - name: chambers-5
    description: a 5-chamber actuator (the same chamber cast 5 times), 1.06 mm punctures in chambers 2, 3, 4
    rig: sim:profile=paper-calibrated,chambers=5
    plan:
      name: benchmark-chambers-5
      description: A 5-chamber actuator.
      blocks:
        - {name: working, condition: {punctures: {}}, chambers: [1, 2, 3, 4, 5], repetitions: 11}
        - {name: punctured-2, condition: {punctures: {2: 1.06}}, chambers: [2], repetitions: 16}
        - {name: punctured-3, condition: {punctures: {3: 1.06}}, chambers: [3], repetitions: 16}
        - {name: punctured-4, condition: {punctures: {4: 1.06}}, chambers: [4], repetitions: 16}
  - name: chambers-9
    description: a 9-chamber actuator (the same chamber cast 9 times), 1.06 mm punctures in chambers 2, 5, 8
    rig: sim:profile=paper-calibrated,chambers=9
    plan:
      name: benchmark-chambers-9
      description: A 9-chamber actuator.
      blocks:
        - {name: working, condition: {punctures: {}}, chambers: [1, 2, 3, 4, 5, 6, 7, 8, 9], repetitions: 6}
        - {name: punctured-2, condition: {punctures: {2: 1.06}}, chambers: [2], repetitions: 16}
        - {name: punctured-5, condition: {punctures: {5: 1.06}}, chambers: [5], repetitions: 16}
        - {name: punctured-8, condition: {punctures: {8: 1.06}}, chambers: [8], repetitions: 16}
