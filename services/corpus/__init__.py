"""The scene corpus: kitchens drawn from a seed (`tamp corpus`) for the corpus benchmark."""
