# Default scale: params.yaml as it is. (The file exists so that every stage can name
# params/${scale}.yaml as a DVC params dependency, whatever the scale.)
{}
