# Dataset 3 of the paper: tip contact. Chamber 3 only, the tip resting on a fixed object;
# 103 episodes, 53 working and 50 punctured.
name: paper-dataset3
description: Tip contact. Chamber 3 perturbed with the tip resting on a fixed object.
protocol: localisation
order: interleaved
shuffle_seed: 0
blocks:
  - name: contact-working
    condition: {punctures: {}, contact: true}
    chambers: [3]
    repetitions: 53
    prompt: Make sure every chamber is intact and rest the tip on the fixed object, then press Enter
  - name: contact-punctured
    condition: {punctures: {3: 1.06}, contact: true}
    chambers: [3]
    repetitions: 50
    prompt: Puncture chamber 3 with the 1.06 mm needle, keep the tip on the object, then press Enter
