"""GREFIT: Gesture REcognition based on FInger Tips, from stereo video."""
